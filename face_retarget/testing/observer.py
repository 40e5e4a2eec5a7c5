"""An in-process rclpy node on a graph's domain, and waiting for conditions on it.

The observer has its own Context, so tests running graphs in parallel never see each other,
and stays on loopback discovery like the node processes.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


class GraphObserver:
    """An rclpy node in this process on a graph's domain, with its own Context and executor.

    The caller spins `executor` (tests, through spin_until), or `background=True` spins it in
    a daemon thread (the reliability checks, which wait on plain predicates).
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

    def close(self) -> None:
        import rclpy

        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextmanager
def ros_context(domain_id: int) -> Iterator[tuple[Any, Any]]:
    """(node, executor) of a GraphObserver in this test process, spun by the caller."""
    observer = GraphObserver(domain_id, name='test_observer')
    try:
        yield observer.node, observer.executor
    finally:
        observer.close()


def spin_until(executor: Any, predicate: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
    """Spin `executor` until `predicate()` holds or `timeout` s pass; the last value of it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return predicate()




def wait_until(predicate: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    """Poll `predicate()` (spun elsewhere, e.g. a background observer) until it holds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())
