"""What the checks add to face_retarget.process_graph: a domain as a context manager, waiting.

Node processes are process_graph.NodeProcess, the observer is process_graph.GraphObserver
spun in the background, and domain ids come from its fcntl locks (the scheme the test suite
uses), so a check never shares a graph with a test run or another check. Discovery stays on
loopback.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

from face_retarget.process_graph import DomainLock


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
