"""How a face moves in time: per-actuator transport delay, lag, rate limit and skin play.

A pneumatic actuator does not jump to its command. Each actuator i here follows its command
u_i(t) with

================  ===========================================================================
effect            model
================  ===========================================================================
transport delay   the valve sees the command d_i seconds after it was sent (tubing, valves)
lag               first order, time constant tau_i: dp/dt = (u_i(t - d_i) - p) / tau_i
rate limit        |dp/dt| <= r_i (a heavy part, such as the jaw, cannot move faster)
skin play         the skin follows p with backlash of width h_i: it only moves once p has
                  pushed past it, so the approach direction shifts the reading by up to h_i
================  ===========================================================================

and the camera reads the face every 1 / camera_rate seconds, showing the face as it was
`camera_delay` frames earlier (ARKit's processing). The settled response (t -> infinity) is the
static model of `face.sim`; only the way there takes time.

Integration is exact between events (a rate-limited first-order lag with piecewise-constant
input has a closed form), so the result does not depend on how often it is advanced.
Parameters: rate limits and skin play are fractions of the actuator's range (per second, and
absolute); delays and time constants in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from face_retarget.face.robot import RobotDescription

DYNAMICS_KEYS = ('delay', 'time_constant', 'rate_limit', 'hysteresis')
# What an actuator does when the file says nothing: a quick pneumatic part (the paper: "mostly,
# it takes less than 0.1 seconds to reach the desired position").
DEFAULT_ACTUATOR = {'delay': 0.01, 'time_constant': 0.02, 'rate_limit': np.inf, 'hysteresis': 0.0}


@dataclass(frozen=True)
class FaceDynamics:
    """Per-actuator dynamics (C,) and the camera that reads the face."""

    delay: np.ndarray           # s
    time_constant: np.ndarray   # s (0: follows its delayed command at once)
    rate_limit: np.ndarray      # fraction of the range per second (inf: none)
    hysteresis: np.ndarray      # fraction of the range (0: none)
    camera_rate: float = 60.0   # frames per second
    camera_delay: int = 1       # frames between capture and delivery

    @property
    def frame_period(self) -> float:
        """Seconds between camera frames."""
        return 1.0 / self.camera_rate

    @property
    def camera_latency(self) -> float:
        """Seconds from a frame's capture to its delivery (`camera_delay` frames)."""
        return self.camera_delay / self.camera_rate

    def settle_estimate(self, fraction: float = 0.99) -> float:
        """Time for the slowest actuator to cover `fraction` of a full-range step (no play)."""
        tau = self.time_constant
        lag = np.where(tau > 0, -tau * np.log(1.0 - fraction), 0.0)
        ramp = np.where(np.isfinite(self.rate_limit), 1.0 / self.rate_limit, 0.0)
        return float(np.max(self.delay + np.maximum(lag, ramp)) + self.camera_latency)


class DynamicsError(ValueError):
    """Dynamics parameters that do not fit; the message names the field."""


def dynamics_from_dict(data: Any, robot: RobotDescription, source: str = '<sim parameters>') -> FaceDynamics:
    """The `dynamics:` block of a sim YAML: camera, defaults for every actuator, overrides."""
    def fail(where: str, problem: str) -> DynamicsError:
        return DynamicsError(f'{source}: dynamics.{where}: {problem}')

    data = data or {}
    if not isinstance(data, dict):
        raise fail('(block)', 'expected a mapping')
    unknown = set(data) - {'camera_rate', 'camera_delay_frames', 'default', 'actuators'}
    if unknown:
        raise fail('(block)', f'unknown keys {sorted(unknown)}')

    def values(spec: Any, where: str, base: dict[str, float]) -> dict[str, float]:
        if spec is None:
            return dict(base)
        if not isinstance(spec, dict):
            raise fail(where, 'expected a mapping of delay, time_constant, rate_limit, hysteresis')
        extra = set(spec) - set(DYNAMICS_KEYS)
        if extra:
            raise fail(where, f'unknown keys {sorted(extra)}')
        out = dict(base)
        for key, value in spec.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise fail(f'{where}.{key}', f'not a number: {value!r}')
            value = float(value)
            if key == 'rate_limit':
                if not value > 0:
                    raise fail(f'{where}.{key}', 'must be positive (omit it for no limit)')
            elif not (np.isfinite(value) and value >= 0):
                raise fail(f'{where}.{key}', 'must be a finite number >= 0')
            if key == 'hysteresis' and value >= 0.5:
                raise fail(f'{where}.{key}', 'must be below 0.5 (a fraction of the range)')
            out[key] = value
        return out

    default = values(data.get('default'), 'default', DEFAULT_ACTUATOR)
    per = {name: dict(default) for name in robot.actuator_names}
    overrides = data.get('actuators') or {}
    if not isinstance(overrides, dict):
        raise fail('actuators', 'expected a mapping of actuator name -> parameters')
    for name, spec in overrides.items():
        if name not in per:
            raise fail(f'actuators.{name}', 'not an actuator of the robot description')
        per[name] = values(spec, f'actuators.{name}', default)
    rate = data.get('camera_rate', 60.0)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 1.0 <= rate <= 1000.0:
        raise fail('camera_rate', f'expected frames per second in [1, 1000], got {rate!r}')
    delay = data.get('camera_delay_frames', 1)
    if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= 30:
        raise fail('camera_delay_frames', f'expected a whole number of frames in [0, 30], got {delay!r}')
    column = {key: np.array([per[n][key] for n in robot.actuator_names]) for key in DYNAMICS_KEYS}
    return FaceDynamics(**column, camera_rate=float(rate), camera_delay=delay)


def random_dynamics(robot: RobotDescription, rng: np.random.Generator) -> FaceDynamics:
    """Dynamics of another face of the same kind: quick parts, a few heavy slower ones."""
    c = robot.num_actuators
    delay = rng.uniform(0.005, 0.018, c)
    tau = rng.uniform(0.008, 0.025, c)
    heavy = rng.random(c) < 0.12
    tau[heavy] = rng.uniform(0.025, 0.045, int(heavy.sum()))
    rate = np.where(heavy, rng.uniform(5.0, 10.0, c), np.inf)
    play = np.where(rng.random(c) < 0.2, rng.uniform(0.0, 0.015, c), 0.0)
    return FaceDynamics(delay, tau, rate, play, camera_rate=60.0, camera_delay=1)


def instant_dynamics(robot: RobotDescription) -> FaceDynamics:
    """A face that settles at once (for faces described without dynamics)."""
    zero = np.zeros(robot.num_actuators)
    return FaceDynamics(zero, zero, np.full(robot.num_actuators, np.inf), zero)


class ActuatorState:
    """The actuators' positions over time, in actuator units, for commands sent at times t.

    `send(t, u)` records a command; `advance(t)` integrates to time t (never backwards) and
    returns the skin positions (C,), which the static model turns into a reading.
    """

    def __init__(self, dynamics: FaceDynamics, robot: RobotDescription,
                 start: np.ndarray | None = None, time: float = 0.0) -> None:
        self.dynamics = dynamics
        self.lower, self.upper = robot.lower, robot.upper
        span = self.upper - self.lower
        limited = np.isfinite(dynamics.rate_limit)
        self._rate = np.where(limited, dynamics.rate_limit, 0.0) * span   # units per second
        self._limited = limited
        self._play = 0.5 * dynamics.hysteresis * span                     # backlash half-width
        self._has_play = bool((self._play > 0).any())
        self._tau = dynamics.time_constant
        with np.errstate(divide='ignore'):
            self._inv_tau = np.where(self._tau > 0, 1.0 / np.where(self._tau > 0, self._tau, 1.0), np.inf)
        self._limited_index = np.flatnonzero(limited)
        self.time = float(time)
        self.position = np.array(robot.rest if start is None else start, dtype=np.float64)
        self.skin = self.position.copy()
        self._input = self.position.copy()
        # Commands sent and not yet seen by every actuator (transport delay): their send times
        # and values, and per actuator the index of the next one it will see.
        self._sent_at: list[float] = []
        self._sent: list[np.ndarray] = []
        self._next = np.zeros(self.position.size, dtype=np.int64)
        self._next_switch = np.inf
        self._delay = dynamics.delay

    def send(self, t: float, commands: np.ndarray) -> None:
        """A command sent at face time t (not before the previous one)."""
        if self._sent_at and t < self._sent_at[-1]:
            raise ValueError(f'commands sent out of order: {t} < {self._sent_at[-1]}')
        self._sent_at.append(float(t))
        self._sent.append(np.minimum(np.maximum(np.asarray(commands, dtype=np.float64), self.lower),
                                     self.upper))
        self._next_switch = self._switch_times().min()

    def _switch_times(self) -> np.ndarray:
        """When each actuator next sees a new command (inf: none is waiting for it)."""
        count = len(self._sent_at)
        waiting = self._next < count
        if not waiting.any():
            return np.full(self._next.size, np.inf)
        sent_at = np.asarray(self._sent_at)
        return np.where(waiting, sent_at[np.minimum(self._next, count - 1)] + self._delay, np.inf)

    def advance(self, t: float) -> np.ndarray:
        """Integrate to time t; the skin positions (C,) there."""
        if t < self.time:
            raise ValueError(f'time went backwards: {t} < {self.time}')
        while self._next_switch <= t:   # most frames: nothing new reaches an actuator
            seen_at = self._switch_times()
            when = float(seen_at.min())
            self._integrate(when)
            switch = np.flatnonzero(seen_at <= when)
            self._input[switch] = np.stack(self._sent)[self._next[switch], switch]
            self._next[switch] += 1
            done = int(self._next.min())   # commands every actuator has seen: forget them
            if done:
                del self._sent_at[:done], self._sent[:done]
                self._next -= done
            self._next_switch = float(self._switch_times().min())
        self._integrate(t)
        return self.skin.copy()

    def _integrate(self, t: float) -> None:
        """Exact rate-limited first-order motion with constant input from self.time to t."""
        dt = t - self.time
        if dt <= 0:
            return
        u, p = self._input, self.position
        # The first-order approach; tau = 0 follows at once (exp(-inf) = 0).
        p = u + (p - u) * np.exp(-dt * self._inv_tau)
        if self._limited_index.size:
            # Rate-limited actuators move in a straight line while the first-order slope
            # gap / tau would exceed the limit, then approach exponentially.
            i = self._limited_index
            ui, pi, tau, rate = u[i], self.position[i], self._tau[i], self._rate[i]
            gap = np.abs(ui - pi)
            t_linear = np.maximum(gap - rate * tau, 0.0) / rate
            linear = np.minimum(dt, t_linear)
            pi = pi + np.sign(ui - pi) * rate * linear
            with np.errstate(divide='ignore'):
                decay = np.exp(-(dt - linear) / tau) if (tau > 0).all() else np.where(
                    tau > 0, np.exp(-(dt - linear) / np.where(tau > 0, tau, 1.0)), 0.0)
            p[i] = ui + (pi - ui) * decay
        self.position = p
        # The skin follows with play; p moves monotonically within one segment, so clamping at
        # the segment's end is exact.
        self.skin = (np.minimum(np.maximum(self.skin, p - self._play), p + self._play)
                     if self._has_play else p)
        self.time = t
