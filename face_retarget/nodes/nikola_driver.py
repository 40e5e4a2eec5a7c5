"""`nikola_driver`: commands/safe -> the face, at the control rate; publishes commands/applied.

Each new command is validated and made safe by `core.safety` on its own (defence in depth:
the driver trusts no upstream filter), smoothed (`core.safety.SafeSetpoints`: EMA, then linear
steps, the paper's 4 steps at 20 Hz) and every tick's setpoint is made safe and checked again
(an average of two safe commands can have both sides of a pair active); the integers sent to
the controller are checked once more after rounding. commands/direct sets a setpoint exactly, with
no smoothing: data collection must apply the sampled command itself. Watchdog: with no command
for `watchdog_timeout` seconds, the face eases to rest at `rest_speed` units per second.

Backends: `sim` (nothing beyond commands/applied, which the `virtual_face` node watches) and
`tcp`, the robot controller. The tcp frame format, newline-delimited JSON (UTF-8):

    {"hello": "face_retarget.nikola/1", "robot": NAME, "actuators": [names...]}   on connect
    {"seq": N, "t": unix seconds, "commands": [int, ...]}                          every tick

Commands are integers in the robot description's ranges, in its actuator order. The controller
need not answer. The link runs in its own thread: connecting, backing off (0.1 s doubling to
`reconnect_max` s) and writing never block the executor; a tick while the link is busy or down
replaces the unsent frame (only the newest setpoint matters) and is counted as dropped.
"""

from __future__ import annotations

import json
import socket
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import RobotDescription, RobotDescriptionError, load_robot
from face_retarget.live.safety import (
    SafeSetpoints,
    SkinSafetyFilter,
    UnsafeCommandError,
    UnsafeInputError,
    integer_ranges,
)
from face_retarget.nodes.common import (
    ACTUATORS,
    COMMAND_QOS,
    StartupError,
    ThrottledWarnings,
    create_or_exit,
    declare,
    to_msg,
)

BACKENDS = ('sim', 'tcp')
PROTOCOL = 'face_retarget.nikola/1'


class TcpRobotLink:
    """Newest-frame-wins TCP sender with reconnect and exponential backoff (no ROS inside)."""

    def __init__(self, host: str, port: int, robot: RobotDescription, *, reconnect_min: float = 0.1,
                 reconnect_max: float = 5.0, timeout: float = 1.0, log=None) -> None:
        self.host, self.port, self.robot = host, port, robot
        self.reconnect_min, self.reconnect_max, self.timeout = reconnect_min, reconnect_max, timeout
        self.log = log or (lambda level, text: None)
        self.safety = SkinSafetyFilter(robot)
        self.connected = False
        self.sent = 0
        self.dropped = 0
        self.connects = 0
        self._seq = 0
        self._pending: bytes | None = None
        self._cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send(self, commands: np.ndarray) -> None:
        """Queue one frame; never blocks. An unsent older frame is replaced (and counted).

        UnsafeCommandError (nothing queued) if the rounded integers break a range or a pair.
        """
        wire = self.safety.to_wire(commands)
        self._seq += 1
        line = json.dumps({'seq': self._seq, 't': time.time(), 'commands': wire}) + '\n'
        with self._cond:
            if self._pending is not None:
                self.dropped += 1
            self._pending = line.encode()
            self._cond.notify()

    def _hello(self) -> bytes:
        return (json.dumps({'hello': PROTOCOL, 'robot': self.robot.name,
                            'actuators': list(self.robot.actuator_names)}) + '\n').encode()

    def _connect(self) -> socket.socket | None:
        delay = self.reconnect_min
        while True:
            with self._cond:
                if self._stop:
                    return None
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.sendall(self._hello())
                self.connects += 1
                self.log('info', f'connected to robot controller {self.host}:{self.port}')
                return sock
            except OSError as exc:
                self.log('warn', f'robot controller {self.host}:{self.port} unreachable '
                         f'({exc.strerror or exc}); retrying in {delay:.1f} s')
            with self._cond:
                self._cond.wait_for(lambda: self._stop, timeout=delay)
            delay = min(self.reconnect_max, delay * 2)

    def _run(self) -> None:
        sock = None
        while True:
            if sock is None:
                sock = self._connect()
                if sock is None:
                    return
                self.connected = True
            with self._cond:
                self._cond.wait_for(lambda: self._stop or self._pending is not None)
                if self._stop:
                    break
                frame, self._pending = self._pending, None
            try:
                sock.sendall(frame)
                self.sent += 1
            except OSError as exc:
                self.log('warn', f'lost robot controller {self.host}:{self.port} '
                         f'({exc.strerror or exc}); reconnecting')
                self.connected = False
                sock.close()
                sock = None
        if sock is not None:
            sock.close()

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=self.timeout + 1.0)


class NikolaDriverNode(Node):
    def __init__(self) -> None:
        super().__init__('nikola_driver')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)",
                             read_only=True)
        backend = declare(self, 'backend', 'sim', f'where commands go: one of {BACKENDS}',
                          read_only=True)
        host = declare(self, 'host', '127.0.0.1', 'tcp backend: robot controller address')
        port = declare(self, 'port', 7000, 'tcp backend: robot controller port', lo=1, hi=65535,
                       integer=True)
        reconnect_max = declare(self, 'reconnect_max', 5.0, 'tcp backend: longest backoff, s',
                                lo=0.1, hi=60.0)
        rate = declare(self, 'control_rate', 20.0, 'setpoints per second (paper: 20)', lo=1.0, hi=1000.0)
        alpha = declare(self, 'ema_alpha', 0.5, 'EMA weight of a new command (1: no smoothing)',
                        lo=0.01, hi=1.0)
        steps = declare(self, 'interpolation_steps', 4, 'ticks from one command to the next (paper: 4)',
                        lo=1, hi=100, integer=True)
        self.watchdog = declare(self, 'watchdog_timeout', 1.0,
                                'seconds without a command before easing to rest', lo=0.05, hi=3600.0)
        rest_speed = declare(self, 'rest_speed', 200.0, 'easing to rest: actuator units per second',
                             lo=0.1, hi=100000.0)
        if backend not in BACKENDS:
            raise StartupError(f'backend {backend!r} is not one of {BACKENDS}')
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        if backend == 'tcp' and not integer_ranges(self.robot):
            raise StartupError('backend tcp sends integer commands: every actuator min and max '
                               f'in {self.robot.source} must be an integer')
        self.rest_step = rest_speed / rate
        self.setpoints = SafeSetpoints(self.robot, alpha=alpha, steps=steps)
        self.warnings = ThrottledWarnings(self)
        self._last_command = None  # monotonic time of the last accepted command
        self._resting_logged = True
        self.link = None
        if backend == 'tcp':
            self.link = TcpRobotLink(host, port, self.robot, reconnect_max=reconnect_max,
                                     log=self._link_log)
        self.publisher = self.create_publisher(Float32MultiArray, 'commands/applied', COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'commands/safe', self._on_safe, COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'commands/direct', self._on_direct, COMMAND_QOS)
        self.create_timer(1.0 / rate, self._tick)

    def _link_log(self, level: str, text: str) -> None:
        if level == 'info':
            self.get_logger().info(text)
        else:
            self.warnings.warn('link', text)

    def _accept(self, msg: Float32MultiArray, topic: str, apply) -> None:
        try:
            apply(msg.data, topic)
        except UnsafeInputError as exc:
            self.warnings.warn('bad_commands', f'dropped commands: {exc}')
            return
        self._last_command = time.monotonic()
        self._resting_logged = False

    def _on_safe(self, msg: Float32MultiArray) -> None:
        self._accept(msg, 'commands/safe', self.setpoints.push)

    def _on_direct(self, msg: Float32MultiArray) -> None:
        self._accept(msg, 'commands/direct', self.setpoints.hold)

    def _tick(self) -> None:
        idle = self._last_command is None or time.monotonic() - self._last_command > self.watchdog
        try:
            if idle and self._last_command is not None:
                applied = self.setpoints.ease_to_rest(self.rest_step)
                if self.setpoints.at_rest and not self._resting_logged:
                    self.get_logger().info('watchdog: no commands, face at rest')
                    self._resting_logged = True
            else:
                applied = self.setpoints.tick()
            if self.link is not None:
                self.link.send(applied)
        except UnsafeCommandError as exc:  # a bug upstream of the wire: send nothing this tick
            self.get_logger().error(str(exc))
            return
        self.publisher.publish(to_msg(applied, ACTUATORS))

    def destroy_node(self) -> None:
        if self.link is not None:
            self.link.close()
        super().destroy_node()


def main(args=None) -> int:
    rclpy.init(args=args)
    node = create_or_exit(NikolaDriverNode, 'nikola_driver')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
