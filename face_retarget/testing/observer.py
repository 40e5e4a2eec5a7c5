"""An in-process rclpy node on a graph's domain, and waiting for conditions on it.

The observer has its own Context, so tests running graphs in parallel never see each other,
and stays on loopback discovery like the node processes. `TopicRecorder` keeps what arrives on
Float32MultiArray topics and waits for it (a count, a value), and for its subscriptions to match
their publishers; `wait_for_subscribers` does the same for a publisher. Shaped like
launch_testing_ros's WaitForTopics, but kept: tests look at every message afterwards.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from face_retarget.testing.waiting import Pause, wait_until

if TYPE_CHECKING:
    from rclpy.executors import Executor
    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rclpy.qos import QoSProfile


class GraphObserver:
    """An rclpy node in this process on a graph's domain, with its own Context and executor.

    The caller spins `executor` (tests, through `wait_until` or a recorder's waits), or
    `background=True` spins it in a daemon thread (the reliability checks, whose own threads
    feed the graph meanwhile).
    """

    def __init__(self, domain_id: int, name: str = 'observer', namespace: str = '/face',
                 background: bool = False) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'  # read at init: stay on loopback
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.background = background
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if background:
            self._thread = threading.Thread(target=self._spin, daemon=True)
            self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutting down underneath us
                return

    @property
    def pause(self) -> Pause:
        """Between two polls: spin the executor, unless a background thread does."""
        return time.sleep if self.background else spin_pause(self.executor)

    def wait_until(self, predicate: Callable[[], object], timeout: float,
                   step: float = 0.05) -> bool:
        """Until `predicate()` holds, letting callbacks run meanwhile."""
        return wait_until(predicate, timeout, step=step, pause=self.pause)

    def recorder(self, *, sensor: Iterable[str] = (), command: Iterable[str] = (),
                 latched: Iterable[str] = ()) -> TopicRecorder:
        """A TopicRecorder on this observer's node, spun the way this observer is."""
        return TopicRecorder(self.node, None if self.background else self.executor,
                             sensor=sensor, command=command, latched=latched)

    def close(self) -> None:
        """Stop spinning and end this observer's context."""
        from rclpy.utilities import try_shutdown

        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        try_shutdown(context=self.context)


@contextmanager
def ros_context(domain_id: int) -> Iterator[tuple[Node, Executor]]:
    """(node, executor) of a GraphObserver in this test process, spun by the caller."""
    observer = GraphObserver(domain_id, name='test_observer')
    try:
        yield observer.node, observer.executor
    finally:
        observer.close()


def spin_pause(executor: Executor) -> Pause:
    """A pause that runs the executor's callbacks meanwhile."""
    def pause(seconds: float) -> None:
        executor.spin_once(timeout_sec=seconds)
    return pause


def spin_until(executor: Executor, predicate: Callable[[], object], timeout: float,
               step: float = 0.05) -> bool:
    """Spin `executor` until `predicate()` holds or `timeout` s pass; whether it holds."""
    return wait_until(predicate, timeout, step=step, pause=spin_pause(executor))


def wait_for_subscribers(publisher: Publisher, timeout: float, executor: Executor | None = None,
                         count: int = 1) -> bool:
    """Until `publisher` has matched `count` subscriptions (so what it sends now arrives)."""
    pause = time.sleep if executor is None else spin_pause(executor)
    return wait_until(lambda: publisher.get_subscription_count() >= count, timeout, step=0.05,
                      pause=pause)


class Message(NamedTuple):
    """One recorded message: arrival (monotonic s), values, layout label, publication time."""

    at: float            # time.monotonic() when it arrived in this process
    values: np.ndarray   # float64 copy of msg.data
    label: str           # the layout's first dimension label ('blendshapes', 'actuators')
    # The publisher's DDS source timestamp (wall clock, s): when it was sent, which a loaded
    # observer that takes it late cannot shift.
    sent: float = float('nan')


class TopicRecorder:
    """Subscribes to Float32MultiArray topics; keeps (arrival time, values, label) per topic.

    Each topic gets the QoS of its stream kind from nodes/common: `sensor` (best effort, the
    60 Hz blendshape streams), `command` (reliable) or `latched` (transient local). With an
    `executor`, the waits spin it; without, something else does (a background observer), and
    the waits only poll. Safe to read while another thread spins.
    """

    def __init__(self, node: Node, executor: Executor | None = None, *,
                 sensor: Iterable[str] = (), command: Iterable[str] = (),
                 latched: Iterable[str] = ()) -> None:
        from std_msgs.msg import Float32MultiArray

        from face_retarget.nodes.common import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS

        qos: dict[str, QoSProfile] = {}
        for topics, profile in ((sensor, SENSOR_QOS), (command, COMMAND_QOS),
                                (latched, LATCHED_QOS)):
            qos.update(dict.fromkeys(topics, profile))
        if not qos:
            raise ValueError('TopicRecorder: name at least one topic')
        self._pause: Pause = time.sleep if executor is None else spin_pause(executor)
        self._lock = threading.Lock()
        self._messages: dict[str, list[Message]] = {topic: [] for topic in qos}
        self.subscriptions = {
            topic: node.create_subscription(Float32MultiArray, topic, self._keeper(topic), profile)
            for topic, profile in qos.items()
        }

    def _keeper(self, topic: str) -> Callable[..., None]:
        """The subscription callback that keeps `topic`'s messages."""
        def keep(msg: Any, info: dict[str, int]) -> None:  # msg: a Float32MultiArray
            dims = msg.layout.dim
            message = Message(time.monotonic(), np.asarray(msg.data, dtype=np.float64),
                              dims[0].label if dims else '',
                              info.get('source_timestamp', 0) * 1e-9 or float('nan'))
            with self._lock:
                self._messages[topic].append(message)
        return keep

    # ---- what arrived ---------------------------------------------------------------------
    def messages(self, topic: str, start: int = 0) -> list[Message]:
        """The messages on `topic` from index `start` on, in arrival order."""
        with self._lock:
            return self._messages[topic][start:]

    def sent_between(self, topic: str, start: float, end: float) -> list[Message]:
        """The messages on `topic` published between wall-clock times `start` and `end`."""
        return [m for m in self.messages(topic) if start <= m.sent <= end]

    def since(self, topic: str, at: float) -> list[Message]:
        """The messages on `topic` that arrived at or after time.monotonic() `at`."""
        return [m for m in self.messages(topic) if m.at >= at]

    def count(self, topic: str) -> int:
        """Messages recorded on `topic` so far."""
        with self._lock:
            return len(self._messages[topic])

    def values(self, topic: str, start: int = 0) -> np.ndarray:
        """(N, size) values of the messages from index `start` on; (0, 0) when there are none."""
        rows = [m.values for m in self.messages(topic, start)]
        return np.stack(rows) if rows else np.zeros((0, 0))

    def clear(self, topic: str) -> None:
        """Forget what `topic` has recorded."""
        with self._lock:
            self._messages[topic].clear()

    def matching(self, topic: str, predicate: Callable[[np.ndarray], object],
                 start: int = 0) -> list[Message]:
        """The messages from index `start` on whose values satisfy `predicate`."""
        return [m for m in self.messages(topic, start) if predicate(m.values)]

    # ---- waiting for it --------------------------------------------------------------------
    def wait_until(self, predicate: Callable[[], object], timeout: float,
                   step: float = 0.05) -> bool:
        """Until `predicate()` holds, letting messages arrive meanwhile."""
        return wait_until(predicate, timeout, step=step, pause=self._pause)

    def wait_for(self, topic: str, count: int = 1, *, timeout: float = 10.0,
                 predicate: Callable[[np.ndarray], object] | None = None, start: int = 0) -> bool:
        """Until `count` messages on `topic` from index `start` on (that satisfy `predicate`)."""
        if predicate is None:
            return self.wait_until(lambda: self.count(topic) - start >= count, timeout)
        check = predicate
        return self.wait_until(lambda: len(self.matching(topic, check, start)) >= count, timeout)

    def wait_for_publishers(self, timeout: float, topics: Iterable[str] | None = None,
                            count: int = 1) -> bool:
        """Until the subscriptions on `topics` (default: all) have each matched `count`
        publishers: from then on what those publish reaches this recorder. Matched, not merely
        discovered: node.count_publishers() sees a publisher before the two have matched."""
        subs = [self.subscriptions[t] for t in (self.subscriptions if topics is None else topics)]
        return self.wait_until(lambda: all(s.get_publisher_count() >= count for s in subs), timeout)
