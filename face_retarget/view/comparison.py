"""Person and robot side by side, live: the newest frames, their differences, the response time.

Thread-safe and ROS-free: a node stores frames as they arrive (cheap, under a lock) and a viewer
takes a `Snapshot` when it draws. The robot's reading is calibrated with the robot default
(its resting reading) as everywhere in the project. Where no default is given (no model file),
it is measured: the mean of the first `rest_frames` observed frames that arrive once the
applied commands have been at the robot's rest pose for `settle_time` seconds. Until then the
robot's raw reading is shown, and the snapshot says so.

Response time: the lag that best aligns the robot's calibrated reading with the person's target
over the last `window` seconds: the lag L in [0, max_lag] minimising the mean absolute
difference between robot(t) and target(t - L), on a 20 ms grid. It is reported only when the
target moved in that window (some shape changed by at least `min_motion`): a held face has no
lag to find.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from face_retarget.face.arkit import ARKIT_NAMES, NUM_BLENDSHAPES

Vector = npt.NDArray[np.float64]
GRID_STEP = 0.02


@dataclass(frozen=True)
class ResponseTime:
    """The lag that best aligns the robot with the person, and how well it does."""

    lag: float                 # seconds
    error: float               # mean |robot - shifted target| per shape at that lag
    window: float              # seconds of history it was found on


@dataclass(frozen=True)
class Snapshot:
    """What the page shows now: both faces, calibrated where possible."""

    version: int               # grows with every accepted or refused frame
    person: Vector | None      # calibrated target
    robot: Vector | None       # calibrated reading (raw until the default is known)
    robot_calibrated: bool
    default_source: str
    differences: list[tuple[str, float, float]]  # (shape, person, robot), largest first
    response: ResponseTime | None
    response_note: str
    counts: dict[str, int] = field(default_factory=dict)


def best_alignment_lag(
    t_target: Vector, target: Vector, t_robot: Vector, robot: Vector, *, max_lag: float,
    step: float = GRID_STEP,
) -> tuple[float, float] | None:
    """(lag, error) aligning robot(t) with target(t - lag); None without enough overlap."""
    start = max(t_robot[0], t_target[0] + max_lag)
    grid = np.arange(start, t_robot[-1], step)
    if grid.size < 10:
        return None
    lags = round(max_lag / step)
    fine = np.arange(grid[0] - lags * step, grid[-1] + 0.5 * step, step)[: grid.size + lags]
    robot_grid = np.column_stack([np.interp(grid, t_robot, robot[:, j]) for j in range(robot.shape[1])])
    target_fine = np.column_stack([np.interp(fine, t_target, target[:, j])
                                   for j in range(target.shape[1])])
    errors = [float(np.abs(robot_grid - target_fine[lags - k: lags - k + grid.size]).mean())
              for k in range(lags + 1)]
    best = int(np.argmin(errors))
    return best * step, errors[best]


class LiveComparison:
    """The person and the robot, live: the newest frames and their history, thread-safe."""

    def __init__(
        self, *, shapes: Sequence[int] | None = None, robot_default: Vector | None = None,
        default_source: str = '', robot_rest: Vector | None = None, settle_time: float = 1.0,
        rest_frames: int = 10, window: float = 5.0, max_lag: float = 2.0, min_motion: float = 0.1,
        top: int = 5,
    ) -> None:
        self.shapes = np.asarray(range(NUM_BLENDSHAPES) if shapes is None else shapes, dtype=np.int64)
        self._default = None if robot_default is None else np.asarray(robot_default, dtype=np.float64)
        self._source = default_source if robot_default is not None else ''
        self._rest = None if robot_rest is None else np.asarray(robot_rest, dtype=np.float64)
        self.settle_time, self.rest_frames = settle_time, rest_frames
        self.window, self.max_lag, self.min_motion, self.top = window, max_lag, min_motion, top
        self._lock = threading.Lock()
        self._person: Vector | None = None
        self._raw: Vector | None = None
        self._history_target: deque[tuple[float, Vector]] = deque()
        self._history_robot: deque[tuple[float, Vector]] = deque()   # raw readings
        self._rest_since: float | None = None
        self._rest_readings: list[Vector] = []
        self._counts = {'target': 0, 'observed': 0, 'refused_target': 0, 'refused_observed': 0}
        self._version = 0

    def _trim(self, history: deque[tuple[float, Vector]], now: float) -> None:
        keep = self.window + self.max_lag + 1.0
        while history and history[0][0] < now - keep:
            history.popleft()

    def add_target(self, values: Vector, t: float) -> None:
        """A calibrated target frame arrived at time t."""
        with self._lock:
            self._person = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
            self._history_target.append((t, self._person))
            self._trim(self._history_target, t)
            self._counts['target'] += 1
            self._version += 1

    def add_applied(self, commands: Vector, t: float) -> None:
        """The commands the robot is holding: tells when it rests (for the measured default)."""
        if self._rest is None:
            return
        at_rest = bool(np.allclose(commands, self._rest, atol=0.5))
        with self._lock:
            if not at_rest:
                self._rest_since = None
            elif self._rest_since is None:
                self._rest_since = t

    def add_observed(self, raw: Vector, t: float) -> None:
        """A raw robot reading arrived at time t (calibrated once the default is known)."""
        with self._lock:
            self._raw = np.asarray(raw, dtype=np.float64)
            settled = self._rest_since is not None and t - self._rest_since >= self.settle_time
            if self._default is None and settled:
                self._rest_readings.append(self._raw)
                if len(self._rest_readings) >= self.rest_frames:
                    self._default = np.mean(self._rest_readings, axis=0)
                    self._source = (f'measured: mean of {self.rest_frames} observed frames at '
                                    f'rest (commands at rest for {self.settle_time:g} s)')
            self._history_robot.append((t, self._raw))
            self._trim(self._history_robot, t)
            self._counts['observed'] += 1
            self._version += 1

    def refuse(self, topic: str) -> None:
        """Count a malformed frame on 'target' or 'observed' (the last good one stays)."""
        with self._lock:
            self._counts[f'refused_{topic}'] += 1
            self._version += 1

    def _response(self, default: Vector, targets: list[tuple[float, Vector]],
                  readings: list[tuple[float, Vector]]) -> tuple[ResponseTime | None, str]:
        if len(targets) < 2 or len(readings) < 2:
            return None, 'waiting for both streams'
        t_target = np.array([t for t, _ in targets])
        t_robot = np.array([t for t, _ in readings])
        recent = t_target >= t_robot[-1] - self.window
        target = np.array([v for _, v in targets])[:, self.shapes]
        if not recent.any() or np.ptp(target[recent], axis=0).max() < self.min_motion:
            return None, f'the person held still over the last {self.window:g} s'
        robot = np.clip(np.array([v for _, v in readings]) - default, 0.0, 1.0)
        found = best_alignment_lag(t_target, target, t_robot, robot[:, self.shapes],
                                   max_lag=self.max_lag)
        if found is None:
            return None, 'not enough overlapping history yet'
        return ResponseTime(found[0], found[1], self.window), ''

    def snapshot(self) -> Snapshot:
        """The current picture; the arithmetic runs outside the lock, on copies."""
        with self._lock:
            default, raw, person = self._default, self._raw, self._person
            targets, readings = list(self._history_target), list(self._history_robot)
            version, counts, source = self._version, dict(self._counts), self._source
        robot = None
        if raw is not None:
            robot = raw if default is None else np.clip(raw - default, 0.0, 1.0)
        differences: list[tuple[str, float, float]] = []
        if person is not None and robot is not None:
            gap = np.abs(person[self.shapes] - robot[self.shapes])
            for k in np.argsort(-gap, kind='stable')[: self.top]:
                i = int(self.shapes[k])
                differences.append((ARKIT_NAMES[i], float(person[i]), float(robot[i])))
        if default is None:
            response, note = None, 'robot default not known yet'
        else:
            response, note = self._response(default, targets, readings)
        source = source or f'pending: raw reading shown until {self.rest_frames} frames at rest are seen'
        return Snapshot(version, person, robot, default is not None, source, differences,
                        response, note, counts)
