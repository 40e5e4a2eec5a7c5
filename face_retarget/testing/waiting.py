"""Waiting for a condition, never for a fixed time: the one polling loop of the harness.

Every wait in the tests, the benchmarks and the reliability checks goes through `wait_until`:
poll a predicate until it holds or a timeout passes. What happens between two polls is the
caller's `pause`: `time.sleep` when something else makes the progress (another process, an
executor spun in a background thread), an executor's `spin_once` when the waiting thread must
itself run the callbacks that make the predicate true (`observer.spin_until`).

`Pacer` is the one exception, and not a wait: it paces a sender at a fixed rate (a phone's
60 Hz stream, a controller's command rate), because the rate is what is being simulated.
"""

from __future__ import annotations

import time
from collections.abc import Callable

# What to do between two polls of a predicate, for at most the given seconds.
Pause = Callable[[float], object]


def wait_until(predicate: Callable[[], object], timeout: float, *, step: float = 0.02,
               pause: Pause = time.sleep) -> bool:
    """Poll `predicate()` until it is true or `timeout` s pass; whether it ended true.

    The predicate is evaluated once more at the deadline, so a condition that becomes true
    during the last pause is not reported as a timeout.
    """
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return bool(predicate())
        pause(min(step, left))


class Pacer:
    """Ticks at a fixed rate from its creation: `wait()` returns at start + k / rate.

    For senders only (a stream of frames at 60 Hz, commands at 20 Hz): the rate is the thing
    simulated, nothing is waited for. Ticks are absolute, so a slow iteration does not slow
    the stream down; `pause` runs in between (an executor's spin_once keeps callbacks coming).
    """

    def __init__(self, rate: float, pause: Pause = time.sleep) -> None:
        if rate <= 0:
            raise ValueError(f'rate must be positive, got {rate}')
        self.period = 1.0 / rate
        self.pause = pause
        self.start = time.monotonic()
        self.ticks = 0

    def wait(self) -> None:
        """Until the next tick (at once if it has already passed)."""
        self.ticks += 1
        due = self.start + self.ticks * self.period
        while (left := due - time.monotonic()) > 0:
            self.pause(left)
