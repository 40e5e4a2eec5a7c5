"""What the checks add to face_retarget.process_graph: a domain, an observer spun in the background.

Node processes are process_graph.NodeProcess and domain ids come from its fcntl locks (the
scheme the test suite uses), so a check never shares a graph with a test run or another check.
Discovery stays on loopback.
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager

from face_retarget.process_graph import DomainLock


class Observer:
    """An rclpy node in this process on the check's domain, spun by a background thread."""

    def __init__(self, domain_id: int, namespace: str = '/face') -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node as RosNode

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = RosNode('reliability_observer', namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutting down underneath us
                return

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def wait_until(predicate, timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


@contextmanager
def domain():
    lock = DomainLock()
    try:
        yield lock.domain_id
    finally:
        lock.release()
