"""Command smoothing for the driver: in time (seconds), or the paper's per-message pipeline.

The paper (IV-D) smooths each solved command with an exponential moving average and steps
linearly to it in 4 sub-steps at 20 Hz (`CommandSmoother`, mode `paper`). Both counts are per
*message*: at 60 Hz input every new command clears the queue after one step, so the face moves
a quarter of the way per tick whatever the time constants of the face are, and the same person
is followed differently at 5, 20 or 60 Hz input.

`TimeSmoother` defines the smoothing in seconds instead. The newest command is held (zero-order
hold) from the moment it arrives, and the setpoint follows it through a continuous-time filter
integrated exactly between events, so the output at the control ticks depends on the input
signal in time, not on how often it was sent:

* `first_order`: y' = (x - y) / tau; 90% of a step in 2.3 tau;
* `critically_damped`: two such stages (y'' = (x - y) / tau^2 - 2 y' / tau): a smooth start,
  no overshoot, 90% in 3.9 tau, less jitter passed through for the same lag;
* `one_euro` (Casiez et al., CHI 2012): a first-order filter whose cut-off rises with the speed
  of the command (`one_euro_beta`), so still faces are smoothed hard and fast moves pass with
  little lag; evaluated at the control ticks.

`lead` (seconds) is a prediction: the setpoint is y + lead * y'. With `lead` equal to a
first_order time constant the filter's own lag is undone (y + tau y' = the held command); with
more, the command is extrapolated ahead along its recent rate, which wins back part of the lag
the face and its camera add downstream (an actuator with time constant `lead` - tau ends up
following the command itself). The overshoot this asks for is clipped to the ranges by the
safety filter that sees every setpoint; the cost is jitter (BENCHMARKS.md measures both).

All vectors are (C,) floats in actuator units. `DriverSettings` holds the driver's defaults in
one place: the node declares its parameters from it and the reliability checks and
benchmarks read it; the default was chosen by `face-retarget bench` (BENCHMARKS.md).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

SMOOTHING_MODES = ('first_order', 'critically_damped', 'one_euro', 'paper')
ONE_EURO_DERIVATIVE_CUTOFF = 1.0  # Hz, the derivative's own low-pass (the authors' default)
# Three ticks are 50 ms at 60 Hz: less than a Python timer and a DDS hop on a general-purpose
# OS may add (measured 2.33 s against a 2.325 s bound on a quiet machine), so at least this.
TIMER_SLACK = 0.1


@dataclass(frozen=True)
class DriverSettings:
    """How `nikola_driver` drives a face. `ema_alpha` and `interpolation_steps` are the
    paper's per-message pipeline (mode `paper`); the other modes use `time_constant`."""

    control_rate: float = 60.0        # setpoints per second
    smoothing: str = 'first_order'    # one of SMOOTHING_MODES
    time_constant: float = 0.015      # s, per filter stage (one_euro: its slowest cut-off)
    # s, the setpoint is y + lead y' (not in mode paper). Twice a first_order time constant:
    # the filter's own lag undone and the held command extrapolated one more constant ahead,
    # against the face's and camera's lag downstream (chosen by `bench`, BENCHMARKS.md).
    lead: float = 0.030
    one_euro_beta: float = 2.0        # one_euro: cut-off rise per (range/s) of command speed
    ema_alpha: float = 0.5            # paper: weight of a new command (1: no smoothing)
    interpolation_steps: int = 4      # paper: ticks from one command to the next
    watchdog_timeout: float = 1.0     # seconds without a command before easing to rest
    rest_speed: float = 200.0         # easing to rest: actuator units per second

    def __post_init__(self) -> None:
        if self.smoothing not in SMOOTHING_MODES:
            raise ValueError(f'smoothing {self.smoothing!r} is not one of {SMOOTHING_MODES}')
        if not self.time_constant > 0 or not self.lead >= 0 or not self.one_euro_beta >= 0:
            raise ValueError('time_constant must be > 0, lead and one_euro_beta >= 0 '
                             f'(got {self.time_constant}, {self.lead}, {self.one_euro_beta})')

    @property
    def rest_step(self) -> float:
        """Largest move toward rest per tick, in actuator units."""
        return self.rest_speed / self.control_rate

    def time_to_rest(self, distance: float) -> float:
        """Worst case from the last command to the face at rest, for an actuator `distance`
        units from its rest: the watchdog's silence, the easing, and three ticks (the tick that
        notices the silence, rounding of the last step, delivery), at least TIMER_SLACK."""
        return (self.watchdog_timeout + distance / self.rest_speed
                + max(3.0 / self.control_rate, TIMER_SLACK))

    def describe(self) -> str:
        """One line naming the setting, for reports."""
        if self.smoothing == 'paper':
            text = (f'paper: EMA {self.ema_alpha:g} + {self.interpolation_steps} steps per '
                    'message')
        else:
            text = f'{self.smoothing} tau {1000 * self.time_constant:g} ms'
            if self.smoothing == 'one_euro':
                text += f' beta {self.one_euro_beta:g}'
            if self.lead:
                text += f', lead {1000 * self.lead:g} ms'
        return f'{text} at {self.control_rate:g} Hz'


class Smoother(Protocol):
    """What the driver needs from a smoother: commands in at times, setpoints out at ticks."""

    current: np.ndarray

    def push(self, commands: np.ndarray, t: float) -> None:
        """A new command arriving at time `t` (seconds, any monotonic clock)."""

    def hold(self, commands: np.ndarray) -> None:
        """Jump to `commands` exactly (data collection)."""

    def tick(self, t: float) -> np.ndarray:
        """The setpoint at tick time `t`."""

    def ease_to_rest(self, max_step: float) -> np.ndarray:
        """One rate-limited step toward rest; smoothing restarts from there."""

    @property
    def at_rest(self) -> bool:
        """Whether the setpoint is the rest pose."""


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
    """The paper's pipeline: each new command is EMA-smoothed, then spread over `steps` ticks.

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

    def push(self, commands: np.ndarray, t: float | None = None) -> None:
        """A new command: smoothed, then spread over the next ticks (unplayed ones dropped).

        The time is not used: this pipeline counts messages and ticks, not seconds.
        """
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

    def tick(self, t: float | None = None) -> np.ndarray:
        """The next setpoint; the last one again when none is queued (`t` is not used)."""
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


class TimeSmoother:
    """The newest command, held, through a filter defined in seconds (module docstring).

    Between events the filter is integrated exactly, so ticks may come late or unevenly and
    commands may arrive at any rate: the setpoint at a time depends only on which commands
    were held when. `scale` (C,) is each actuator's range, the unit of `one_euro_beta`.
    """

    def __init__(self, rest: np.ndarray, mode: str = 'first_order', time_constant: float = 0.03,
                 lead: float = 0.0, one_euro_beta: float = 2.0,
                 scale: np.ndarray | None = None) -> None:
        if mode not in SMOOTHING_MODES or mode == 'paper':
            raise ValueError(f'TimeSmoother mode {mode!r} is not one of {SMOOTHING_MODES[:-1]}')
        if not time_constant > 0:
            raise ValueError(f'time_constant must be > 0, got {time_constant}')
        self.rest = np.asarray(rest, dtype=np.float64)
        self.mode, self.time_constant, self.lead = mode, float(time_constant), float(lead)
        self.one_euro_beta = float(one_euro_beta)
        self.scale = (np.ones_like(self.rest) if scale is None
                      else np.maximum(np.asarray(scale, dtype=np.float64), 1e-9))
        self.current = self.rest.copy()    # the setpoint last emitted (with lead)
        self._restart(self.rest)

    def _restart(self, value: np.ndarray) -> None:
        self._y = np.asarray(value, dtype=np.float64).copy()   # the filtered command
        self._v = np.zeros_like(self._y)                       # its rate of change, units/s
        self._x = self._y.copy()                               # the held input
        self._t: float | None = None                           # time the state is at

    def _advance(self, t: float) -> None:
        """Integrate the continuous filters from the state's time to `t` with the held input."""
        if self._t is None:
            self._t = t
            return
        dt = t - self._t
        if dt <= 0:
            return
        self._t = t
        tau, x = self.time_constant, self._x
        if self.mode == 'first_order':
            self._y = x + (self._y - x) * math.exp(-dt / tau)
            self._v = (x - self._y) / tau
        elif self.mode == 'critically_damped':
            w = 1.0 / tau
            e = self._y - x
            b = self._v + w * e
            decay = math.exp(-w * dt)
            self._y = x + (e + b * dt) * decay
            self._v = (self._v - w * b * dt) * decay
        else:  # one_euro: a sampled filter, one step per tick
            def alpha(cutoff: np.ndarray | float) -> np.ndarray:
                return np.asarray(1.0 / (1.0 + 1.0 / (2.0 * math.pi * np.asarray(cutoff) * dt)))
            speed = (x - self._y) / dt
            self._v = self._v + alpha(ONE_EURO_DERIVATIVE_CUTOFF) * (speed - self._v)
            cutoff = (1.0 / (2.0 * math.pi * tau)
                      + self.one_euro_beta * np.abs(self._v) / self.scale)
            self._y = self._y + alpha(cutoff) * (x - self._y)

    def push(self, commands: np.ndarray, t: float) -> None:
        """Hold `commands` from time `t` on (the old command was held until then)."""
        if self.mode != 'one_euro':
            self._advance(t)
        elif self._t is None:
            self._t = t
        self._x = np.asarray(commands, dtype=np.float64).copy()

    def hold(self, commands: np.ndarray) -> None:
        """Jump to `commands` exactly, at rest there (data collection)."""
        self._restart(commands)
        self.current = self._y.copy()

    def tick(self, t: float) -> np.ndarray:
        """The setpoint at time `t`: the filtered command, plus `lead` times its rate."""
        self._advance(t)
        self.current = self._y + self.lead * self._v if self.lead else self._y.copy()
        return self.current

    def ease_to_rest(self, max_step: float) -> np.ndarray:
        """One step toward rest; the filter restarts from there when commands return."""
        self.current = rate_limit(self.current, self.rest, max_step)
        self._restart(self.current)
        return self.current

    @property
    def at_rest(self) -> bool:
        """Whether the setpoint is the rest pose."""
        return bool(np.allclose(self.current, self.rest))


def make_smoother(settings: DriverSettings, rest: np.ndarray, scale: np.ndarray | None = None,
                  current: np.ndarray | None = None) -> Smoother:
    """The smoother `settings` name, starting held at `current` (default: rest)."""
    smoother: Smoother
    if settings.smoothing == 'paper':
        smoother = CommandSmoother(rest, alpha=settings.ema_alpha,
                                   steps=settings.interpolation_steps)
    else:
        smoother = TimeSmoother(rest, settings.smoothing, settings.time_constant, settings.lead,
                                settings.one_euro_beta, scale)
    if current is not None:
        smoother.hold(current)
    return smoother
