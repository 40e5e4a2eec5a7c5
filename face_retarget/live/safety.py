"""Skin safety as one ROS-free piece, used by `safety_filter` and again by `nikola_driver`.

The silicone skin tears when both actuators of an antagonistic pair pull at once, and an
actuator driven outside its range can break. Everything that reaches a face goes through
`SkinSafetyFilter`:

* `validate` takes raw, untrusted input (any length, dtype, NaN, inf) and either returns a
  float vector of the right size or raises `UnsafeInputError` (with a stable `reason`), so the
  caller sends nothing. Finite values outside a range are *not* refused: an optimiser overshoot
  is legitimate and is clipped.
* `filter` = validate, `make_safe`, optional per-message rate limit, and `make_safe` again (a
  step from one safe command toward another can have both sides of a pair active).
* `enforce` is the last gate before a face: make safe, then verify; `to_wire` gives the integer
  commands a controller receives and verifies them again after rounding.

`SafeSetpoints` is the driver's pipeline (smoothing, easing to rest) with every
setpoint it emits enforced, so intermediate commands are safe too.
"""

from __future__ import annotations

import numpy as np

from face_retarget.face.robot import RobotDescription
from face_retarget.live.smoothing import DriverSettings, make_smoother, rate_limit

# Rejection reasons (stable keys for warning throttling and tests).
WRONG_SIZE = 'wrong_size'
NOT_NUMERIC = 'not_numeric'
NOT_FINITE = 'not_finite'


class UnsafeInputError(ValueError):
    """Input that must not reach a face; nothing is sent. `reason` is one of the keys above."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class UnsafeCommandError(RuntimeError):
    """A command that failed the final check after being made safe: a bug, never sent."""


class SkinSafetyFilter:
    """Validate untrusted commands and make them safe for `robot`; `max_step` > 0 rate-limits."""

    def __init__(self, robot: RobotDescription, max_step: float = 0.0) -> None:
        if not np.isfinite(max_step) or max_step < 0:
            raise ValueError(f'max_step must be a finite number >= 0, got {max_step}')
        self.robot = robot
        self.max_step = float(max_step)
        self.last: np.ndarray | None = None

    def validate(self, raw: object, what: str = 'commands') -> np.ndarray:
        """Raw input -> float64 vector of the robot's size, or UnsafeInputError saying why."""
        size = self.robot.num_actuators
        try:
            array = np.asarray(raw)
        except (ValueError, TypeError) as exc:  # ragged nesting, objects numpy cannot hold
            raise UnsafeInputError(NOT_NUMERIC, f'{what}: not an array of numbers ({exc})') from None
        # Strings, booleans, complex and objects are not commands, even if they would convert.
        if array.dtype.kind not in 'iuf':
            raise UnsafeInputError(NOT_NUMERIC, f'{what}: expected numbers, got dtype {array.dtype}')
        if array.ndim != 1 or array.size != size:
            raise UnsafeInputError(
                WRONG_SIZE, f'{what}: expected {size} values, got shape {array.shape}')
        values = array.astype(np.float64)
        if not np.isfinite(values).all():
            i = int(np.flatnonzero(~np.isfinite(values))[0])
            raise UnsafeInputError(
                NOT_FINITE, f'{what}: {self.robot.actuator_names[i]} is {values[i]} (NaN or inf)')
        return values

    def filter(self, raw: object, what: str = 'commands') -> np.ndarray:
        """Validate, make safe, rate-limit (then safe again); remembers the result for the next."""
        safe = self.enforce(self.validate(raw, what))
        if self.max_step > 0 and self.last is not None:
            safe = self.enforce(rate_limit(self.last, safe, self.max_step))
        self.last = safe
        return safe

    def enforce(self, commands: np.ndarray) -> np.ndarray:
        """Make a finite (C,) vector safe and check it; UnsafeCommandError if that failed."""
        safe = self.robot.make_safe(commands)
        if self.robot.violations(safe).any():
            raise UnsafeCommandError(f'make_safe produced an unsafe command: {safe.tolist()}')
        return safe

    def to_wire(self, commands: np.ndarray) -> list[int]:
        """The integers a controller gets, checked after rounding (nothing unsafe leaves)."""
        wire = np.rint(np.asarray(commands, dtype=np.float64))
        if wire.shape != (self.robot.num_actuators,) or self.robot.violations(wire).any():
            raise UnsafeCommandError(f'refusing to send unsafe commands {wire.tolist()}')
        return [int(c) for c in wire]


def integer_ranges(robot: RobotDescription) -> bool:
    """Whether every min and max is an integer: needed for an integer wire format."""
    bounds = np.concatenate([robot.lower, robot.upper])
    return bool(np.all(bounds == np.rint(bounds)))


class SafeSetpoints:
    """The driver's setpoints: a smoother (`live.smoothing`, chosen by `DriverSettings`)
    behind the filter.

    Commands in are validated and made safe (`UnsafeInputError` leaves the state unchanged);
    every setpoint out, smoothed, led or easing to rest, is enforced again: an average of two
    safe commands can have both sides of a pair active, and a lead overshoots the range.
    """

    def __init__(self, robot: RobotDescription, settings: DriverSettings | None = None) -> None:
        self.safety = SkinSafetyFilter(robot)
        self.robot = robot
        self.settings = settings or DriverSettings()
        self.smoother = make_smoother(self.settings, robot.rest, robot.upper - robot.lower)

    def configure(self, settings: DriverSettings) -> None:
        """New smoothing settings, from the current setpoint on (nothing jumps)."""
        current = self.smoother.current.copy()
        self.settings = settings
        self.smoother = make_smoother(settings, self.robot.rest,
                                      self.robot.upper - self.robot.lower, current=current)

    def push(self, raw: object, t: float, what: str = 'commands') -> None:
        """A command arriving at time `t`, to approach smoothly."""
        self.smoother.push(self.safety.enforce(self.safety.validate(raw, what)), t)

    def hold(self, raw: object, what: str = 'commands') -> None:
        """A command to apply exactly at the next tick (data collection)."""
        self.smoother.hold(self.safety.enforce(self.safety.validate(raw, what)))

    def tick(self, t: float) -> np.ndarray:
        """The setpoint at tick time `t`, enforced."""
        return self.safety.enforce(self.smoother.tick(t))

    def ease_to_rest(self, max_step: float) -> np.ndarray:
        """One step toward rest, enforced."""
        return self.safety.enforce(self.smoother.ease_to_rest(max_step))

    @property
    def at_rest(self) -> bool:
        """Whether the setpoint is the rest pose."""
        return self.smoother.at_rest
