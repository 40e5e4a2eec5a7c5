"""The optimiser's loop without ROS: only the newest target is solved, a failing solve is
reported and the next target is served, and the warm start follows its settings."""

from __future__ import annotations

import threading
import time

import numpy as np
from support.models import intact_target, orphan_target, truncated_train_set_model

from face_retarget import load_retargeter
from face_retarget.live.solving import NewestWorker
from face_retarget.testing.observer import wait_until


def test_only_the_newest_item_is_handled_when_the_worker_is_busy():
    handled: list[int] = []
    started, release = threading.Event(), threading.Event()

    def handle(item: int) -> None:
        started.set()
        release.wait(10)
        handled.append(item)

    worker = NewestWorker(handle, on_error=lambda exc: None)
    try:
        worker.submit(1)
        assert started.wait(10)
        for item in range(2, 11):  # a burst while item 1 is being handled
            worker.submit(item)
        release.set()
        assert wait_until(worker.idle, 10)
        assert handled == [1, 10] and worker.handled == 2 and worker.failed == 0
    finally:
        worker.close()


def test_a_failing_item_is_reported_and_the_next_one_is_served():
    results: list[float] = []
    errors: list[Exception] = []

    def handle(divisor: float) -> None:
        results.append(1.0 / divisor)   # 0 raises ZeroDivisionError

    def prepare() -> None:
        raise RuntimeError('warm-up failed')  # reported too; the worker still starts

    worker = NewestWorker(handle, on_error=errors.append, prepare=prepare)
    try:
        for divisor in (0.0, 2.0, 0.0, 4.0):
            worker.submit(divisor)
            assert wait_until(worker.idle, 10)
        assert results == [0.5, 0.25]
        assert [type(e) for e in errors] == [RuntimeError, ZeroDivisionError, ZeroDivisionError]
        assert worker.handled == 2 and worker.failed == 2
    finally:
        worker.close()
    assert worker.stopping


def test_a_real_solve_that_raises_does_not_stop_the_worker(tmp_path, robot):
    retargeter = load_retargeter(truncated_train_set_model(tmp_path / 'model.pt', robot),
                                 robot=robot)
    solved: list[np.ndarray] = []
    errors: list[Exception] = []
    worker = NewestWorker(lambda t: solved.append(retargeter.solve(t[None, :])[0]), errors.append)
    try:
        for target in (orphan_target(), intact_target(), orphan_target(), intact_target()):
            worker.submit(target)
            assert wait_until(worker.idle, 60)
    finally:
        worker.close()
    assert len(solved) == 2 and all(not robot.violations(c).any() for c in solved)
    assert len(errors) == 2 and all(isinstance(e, IndexError) for e in errors)


def test_close_while_idle_ends_the_thread_at_once():
    before = set(threading.enumerate())
    worker = NewestWorker(lambda item: None, on_error=lambda exc: None)
    started = time.monotonic()
    worker.close(timeout=30.0)
    assert time.monotonic() - started < 5.0
    assert worker.stopping and set(threading.enumerate()) <= before
