"""The ROS-backed face backend (`--face ros`): a face on the running graph, both protocols.

Timed protocol: `apply` publishes the command on commands/direct (the driver applies it
exactly, no smoothing), `read` returns the next blendshapes/observed frame (t: its arrival on
this process's monotonic clock), `camera_rate` is measured from the frames' arrivals. So the
collection's settle detection (`data.timed`) runs on the live camera stream.

Settled protocol: for each command row, publish it, wait until commands/applied shows it,
wait `settle_time`, then take the first frame that arrived after that.

It works with the `virtual_face` node or a real robot and camera, and it is what the
`collector` node and `face-retarget collect --face ros` use, so collection over ROS is the
same loop (`data.collection.collect`).
"""

from __future__ import annotations

import collections
import functools
import os
import threading
import time
from collections.abc import Callable

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face import arkit
from face_retarget.face.backend import FaceBackendError
from face_retarget.face.robot import RobotDescription
from face_retarget.nodes.common import ACTUATORS, COMMAND_QOS, SENSOR_QOS, to_msg

DEFAULT_NAMESPACE = '/face'


class RosFaceBackend:
    """A face backend whose face is on the ROS graph (driver + camera or virtual_face)."""

    def __init__(
        self,
        robot: RobotDescription,
        *,
        node: Node | None = None,
        namespace: str | None = None,
        settle_time: float | None = None,
        timeout: float = 5.0,
        discovery_timeout: float | None = None,
    ) -> None:
        self.robot = robot
        self.settle_time = robot.settle_time if settle_time is None else float(settle_time)
        self.timeout = timeout
        if discovery_timeout is None:
            discovery_timeout = float(os.environ.get('FACE_RETARGET_DISCOVERY_TIMEOUT', 10.0))
        self.discovery_timeout = discovery_timeout
        self._own: tuple[Context, SingleThreadedExecutor, threading.Thread] | None = None
        if node is None:
            # Standalone (face-retarget collect --face ros): our own context, spun in a thread.
            namespace = namespace or os.environ.get('FACE_RETARGET_NAMESPACE', DEFAULT_NAMESPACE)
            context = Context()
            rclpy.init(context=context)
            node = Node('ros_face', namespace=namespace, context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            thread = threading.Thread(target=executor.spin, daemon=True)
            thread.start()
            self._own = (context, executor, thread)
        self.node = node
        self._cond = threading.Condition()
        self._observed: tuple[float, np.ndarray] | None = None
        self._arrivals: collections.deque[float] = collections.deque(maxlen=60)
        self._last_read = -1.0
        self._applied: np.ndarray | None = None
        self._applied_at = 0.0
        self._discovered = False
        self._stopping = False
        self.publisher = node.create_publisher(Float32MultiArray, 'commands/direct', COMMAND_QOS)
        self._subs = [
            node.create_subscription(Float32MultiArray, 'blendshapes/observed', self._on_observed,
                                     SENSOR_QOS),
            node.create_subscription(Float32MultiArray, 'commands/applied', self._on_applied,
                                     COMMAND_QOS),
        ]

    def _on_observed(self, msg: Float32MultiArray) -> None:
        data = np.asarray(msg.data, dtype=np.float64)
        if data.size != arkit.NUM_BLENDSHAPES or not np.isfinite(data).all():
            return  # observe() times out with a clear message if only garbage arrives
        with self._cond:
            now = time.monotonic()
            self._observed = (now, data)
            self._arrivals.append(now)
            self._cond.notify_all()

    def _on_applied(self, msg: Float32MultiArray) -> None:
        with self._cond:
            self._applied = np.asarray(msg.data, dtype=np.float64)
            self._applied_at = time.monotonic()
            self._cond.notify_all()

    def _wait(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        with self._cond:
            done = self._cond.wait_for(lambda: self._stopping or predicate(), timeout=timeout)
            if self._stopping:
                raise FaceBackendError('--face ros: stopped while waiting for the face')
            if not done:
                ns = self.node.get_namespace().rstrip('/')
                raise FaceBackendError(f'--face ros: {what} within {timeout:.1f} s on {ns}/: '
                                       'are nikola_driver and the camera (or virtual_face) running?')

    def _discover(self) -> None:
        """Wait for the driver and a camera, so that the first command is not lost."""
        self._wait(lambda: self.publisher.get_subscription_count() > 0 and self._observed is not None,
                   self.discovery_timeout, 'no driver on commands/direct or no blendshapes/observed')
        self._discovered = True

    def observe(self, commands: np.ndarray) -> np.ndarray:
        """Settled readings (N, 52): each row applied, settle_time waited, the next frame."""
        commands = np.atleast_2d(np.asarray(commands, dtype=np.float64))
        if commands.shape[1] != self.robot.num_actuators:
            raise FaceBackendError(
                f'expected commands of shape (N, {self.robot.num_actuators}), got {commands.shape}')
        if not self._discovered:
            self._discover()
        readings = []
        for row in commands:
            wanted = self.robot.make_safe(row)
            self.publisher.publish(to_msg(wanted, ACTUATORS))
            self._wait(functools.partial(self._applied_is, wanted), self.timeout,
                       'the driver did not apply the command on commands/applied')
            settled = time.monotonic() + self.settle_time
            time.sleep(self.settle_time)
            self._wait(functools.partial(self._observed_since, settled),
                       self.timeout, 'no blendshapes/observed frame after settling')
            with self._cond:
                observed = self._observed
            if observed is None:  # cannot happen: the wait above saw a frame
                raise FaceBackendError('--face ros: no blendshapes/observed frame')
            readings.append(observed[1].copy())
        return np.clip(np.stack(readings), 0.0, 1.0)

    def _applied_is(self, wanted: np.ndarray) -> bool:
        applied = self._applied
        return applied is not None and applied.shape == wanted.shape and np.allclose(applied, wanted)

    def _observed_since(self, t: float) -> bool:
        return self._observed is not None and self._observed[0] >= t

    # ---- the timed protocol ----------------------------------------------------------------
    @property
    def camera_rate(self) -> float:
        """Frames per second of blendshapes/observed, measured from the recent arrivals."""
        if not self._discovered:
            self._discover()
        self._wait(lambda: len(self._arrivals) >= 5, self.timeout,
                   'too few blendshapes/observed frames to measure the camera rate')
        with self._cond:
            span = self._arrivals[-1] - self._arrivals[0]
            return (len(self._arrivals) - 1) / span if span > 0 else float('inf')

    def apply(self, commands: np.ndarray) -> float:
        """Send one command (C,) to the driver on commands/direct, made safe first; returns
        the moment commands/applied showed it (this process's monotonic clock)."""
        row = np.asarray(commands, dtype=np.float64).reshape(-1)
        if row.shape != (self.robot.num_actuators,):
            raise FaceBackendError(f'expected {self.robot.num_actuators} commands, got {row.shape}')
        if not self._discovered:
            self._discover()
        wanted = self.robot.make_safe(row)
        self.publisher.publish(to_msg(wanted, ACTUATORS))
        self._wait(functools.partial(self._applied_is, wanted), self.timeout,
                   'the driver did not apply the command on commands/applied')
        return self._applied_at

    def read(self) -> tuple[float, np.ndarray]:
        """The next blendshapes/observed frame after the one read last: (arrival, (52,))."""
        if not self._discovered:
            self._discover()
        self._wait(lambda: self._observed is not None and self._observed[0] > self._last_read,
                   self.timeout, 'no new blendshapes/observed frame')
        with self._cond:
            observed = self._observed
        if observed is None:  # cannot happen: the wait above saw a frame
            raise FaceBackendError('--face ros: no blendshapes/observed frame')
        self._last_read = observed[0]
        return observed[0], observed[1].copy()

    def stop(self) -> None:
        """Make a running observe() give up at once (shutdown from another thread)."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()

    def close(self) -> None:
        """Stop waiting, and end the context this backend made for itself."""
        self.stop()
        if self._own is not None:
            context, executor, thread = self._own
            executor.shutdown()
            thread.join(timeout=2.0)
            self.node.destroy_node()
            rclpy.try_shutdown(context=context)
            self._own = None
