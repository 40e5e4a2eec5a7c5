"""Command smoothing for the driver (paper, IV-D): EMA, then linear interpolation.

The paper smooths solved commands with an exponential moving average and then steps linearly
from the previous to the next command in 4 sub-steps, so a loop at ~5 Hz drives the face at
20 Hz. Also here: per-step rate limiting and easing to rest when commands stop.
All functions work on (C,) float vectors in actuator units. `DriverSettings` holds the
driver's defaults in one place: the node declares its parameters from it and the reliability
checks read it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DriverSettings:
    """How `nikola_driver` drives a face; the defaults are the paper's (4 steps at 20 Hz)."""

    control_rate: float = 20.0        # setpoints per second
    ema_alpha: float = 0.5            # weight of a new command (1: no smoothing)
    interpolation_steps: int = 4      # ticks from one command to the next
    watchdog_timeout: float = 1.0     # seconds without a command before easing to rest
    rest_speed: float = 200.0         # easing to rest: actuator units per second

    @property
    def rest_step(self) -> float:
        """Largest move toward rest per tick, in actuator units."""
        return self.rest_speed / self.control_rate

    def time_to_rest(self, distance: float) -> float:
        """Worst case from the last command to the face at rest, for an actuator `distance`
        units from its rest: the watchdog's silence, the easing, and three ticks (the tick that
        notices the silence, rounding of the last step, delivery)."""
        return self.watchdog_timeout + distance / self.rest_speed + 3.0 / self.control_rate


def rate_limit(previous: np.ndarray, target: np.ndarray, max_step: float | np.ndarray) -> np.ndarray:
    """Move from `previous` toward `target` by at most `max_step` per actuator."""
    previous = np.asarray(previous, dtype=np.float64)
    step = np.clip(np.asarray(target, dtype=np.float64) - previous, -max_step, max_step)
    limited: np.ndarray = previous + step
    return limited


def interpolate(previous: np.ndarray, target: np.ndarray, steps: int) -> np.ndarray:
    """(steps, C) evenly spaced setpoints after `previous`, the last one equal to `target`."""
    if steps < 1:
        raise ValueError(f'steps must be at least 1, got {steps}')
    previous = np.asarray(previous, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    frac = np.arange(1, steps + 1, dtype=np.float64)[:, None] / steps
    setpoints: np.ndarray = previous[None, :] + frac * (target - previous)[None, :]
    return setpoints


class ExponentialMovingAverage:
    """y <- alpha x + (1 - alpha) y; the first value is taken as it is."""

    def __init__(self, alpha: float) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f'alpha must lie in (0, 1], got {alpha}')
        self.alpha = alpha
        self.value: np.ndarray | None = None

    def update(self, x: np.ndarray) -> np.ndarray:
        """Blend in one value; the smoothed value."""
        x = np.asarray(x, dtype=np.float64)
        self.value = x.copy() if self.value is None else self.alpha * x + (1 - self.alpha) * self.value
        return self.value

    def reset(self, value: np.ndarray | None = None) -> None:
        """Forget the history; start again from `value` (or from the next update)."""
        self.value = None if value is None else np.asarray(value, dtype=np.float64).copy()


class CommandSmoother:
    """The driver's pipeline: each new command is EMA-smoothed, then spread over `steps` ticks.

    `push` queues the interpolation from the last setpoint to the new smoothed value (dropping
    any not yet played: the newest command wins, there is no backlog); `tick` returns the next
    setpoint, holding the last one when the queue is empty. `hold` jumps straight to a value
    (exact commands for data collection); `ease_to_rest` moves toward rest by `max_step`.
    """

    def __init__(self, rest: np.ndarray, alpha: float = 0.5, steps: int = 4) -> None:
        if steps < 1:
            raise ValueError(f'steps must be at least 1, got {steps}')
        self.rest = np.asarray(rest, dtype=np.float64)
        self.ema = ExponentialMovingAverage(alpha)
        self.steps = steps
        self.current = self.rest.copy()
        self._queue: deque[np.ndarray] = deque()

    def push(self, commands: np.ndarray) -> None:
        """A new command: smoothed, then spread over the next ticks (unplayed ones dropped)."""
        if self.ema.value is None:
            self.ema.reset(self.current)  # start smoothing from where the face is
        smoothed = self.ema.update(commands)
        self._queue.clear()
        self._queue.extend(interpolate(self.current, smoothed, self.steps))

    def hold(self, commands: np.ndarray) -> None:
        """Jump to `commands` exactly at the next tick (data collection)."""
        self.current = np.asarray(commands, dtype=np.float64).copy()
        self.ema.reset(self.current)
        self._queue.clear()

    def tick(self) -> np.ndarray:
        """The next setpoint; the last one again when none is queued."""
        if self._queue:
            self.current = self._queue.popleft()
        return self.current

    def ease_to_rest(self, max_step: float) -> np.ndarray:
        """One step toward rest; the smoothing restarts from there when commands return."""
        self._queue.clear()
        self.current = rate_limit(self.current, self.rest, max_step)
        self.ema.reset()
        return self.current

    @property
    def at_rest(self) -> bool:
        """Whether the setpoint is the rest pose."""
        return bool(np.allclose(self.current, self.rest))
