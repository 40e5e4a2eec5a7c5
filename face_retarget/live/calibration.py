"""User calibration (paper, III-D): a neutral face from 10 frames over one second.

targets = raw - neutral, clipped to [0, 1] (`face.arkit.calibrate`). A neutral is refused when
the frames moved: their per-blendshape variance must stay under a threshold.
"""

from __future__ import annotations

from collections import deque

import numpy as np

CALIBRATION_FRAMES = 10
CALIBRATION_INTERVAL = 0.1       # seconds between calibration frames
MAX_NEUTRAL_VARIANCE = 2e-3      # per blendshape; a still face varies far less
# How long a relaxed still pose keeps the neutral down (s), and how far the neutral moves per
# still moment toward a higher lowest pose once no lower one is that recent (a new user's
# higher resting face). Chosen on alex_rom_3 (the training take; alex_rom_4 and the Live Link
# packets are held out), a 134 s range-of-motion take with only 10 still seconds: the mean
# |target error| against its button neutral, summed over the judged shapes, was 0.258 with no
# memory (every higher still pose pulled at up_rate 0.02, as before), 0.070 at 30 s, 0.032 at
# 60 s, 0.020 at 120 s; 60 s keeps a new user waiting at most a minute before the neutral
# starts to rise.
NEUTRAL_MEMORY = 60.0
UP_RATE = 0.02
# A still pose is more relaxed than the neutral only if no shape in it is higher than the
# neutral's by more than a still face's own frame-to-frame spread (the standard deviation the
# calibration threshold allows): a lower total alone also fits a look upward (eyeLookDown and
# eyeBlink fall while eyeLookUp and eyeWide rise), which is gaze, not rest.
MAX_RELAXED_RISE = float(np.sqrt(MAX_NEUTRAL_VARIANCE))


class CalibrationError(ValueError):
    """Calibration refused; the message says why."""


def neutral_from_frames(
    frames: np.ndarray, max_variance: float = MAX_NEUTRAL_VARIANCE
) -> np.ndarray:
    """Mean of calibration frames (K, 52), refused if any blendshape varies too much."""
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[0] < 2:
        raise CalibrationError(f'need at least 2 calibration frames, got {frames.shape[0]}')
    if not np.isfinite(frames).all():
        raise CalibrationError('calibration frames contain NaN or inf')
    variance = frames.var(axis=0)
    worst = int(np.argmax(variance))
    if variance[worst] > max_variance:
        from face_retarget.face.arkit import ARKIT_NAMES

        name = ARKIT_NAMES[worst] if frames.shape[1] == len(ARKIT_NAMES) else f'#{worst}'
        raise CalibrationError(
            f'face moved during calibration: variance of {name} is {variance[worst]:.2g} '
            f'(threshold {max_variance:.2g}); hold a neutral face and try again'
        )
    neutral: np.ndarray = frames.mean(axis=0)
    return neutral


def take_neutral(
    times: np.ndarray, frames: np.ndarray, start: float = 0.0,
    max_variance: float = MAX_NEUTRAL_VARIANCE,
) -> np.ndarray:
    """A recorded take's neutral: its calibration frames from `start` (10 at 0.1 s), checked."""
    return neutral_from_frames(frames[calibration_frame_indices(times, start=start)], max_variance)


def calibration_frame_indices(
    times: np.ndarray,
    start: float = 0.0,
    count: int = CALIBRATION_FRAMES,
    interval: float = CALIBRATION_INTERVAL,
) -> np.ndarray:
    """Indices of the frames nearest to start, start + interval, ... (a recorded take)."""
    times = np.asarray(times, dtype=np.float64)
    wanted = start + interval * np.arange(count)
    if times.size == 0 or wanted[-1] > times[-1] + interval:
        raise CalibrationError(
            f'recording too short for {count} calibration frames at {interval} s intervals'
        )
    nearest: np.ndarray = np.abs(times[None, :] - wanted[:, None]).argmin(axis=1)
    return nearest


class NeutralTracker:
    """Automatic neutral tracking, for when nobody can press a calibration button.

    The paper leaves this open (V-B: "it is not possible to ask the user to calibrate"). This
    tracker uses what a conversation gives: people return to a resting face between
    expressions, and expressions are excursions *up* from it. Frames are grouped into windows
    of `window` frames at least `interval` apart; a window whose variance passes the
    calibration threshold is a *still* pose. A still pose lower (less expressive, summed over
    the shapes) than the neutral, with no shape higher than the neutral's by more than
    `max_rise`, pulls it down at once (`down_rate`). Any other still pose, such as a held smile
    or a look upward, moves it only when no still pose of the last `memory` seconds is as
    relaxed as the neutral (no higher in total, no shape above it by more than `max_rise`), and
    then slowly (`up_rate`) toward the lowest of them, never past it: so a held expression
    does not creep in while the person has relaxed within that time. A new user with a resting
    face lower in every shape is followed within a few still moments; one with a higher (or a
    partly higher) resting face once every pose as relaxed as the neutral is older than
    `memory`.
    """

    def __init__(
        self,
        window: int = CALIBRATION_FRAMES,
        interval: float = CALIBRATION_INTERVAL,
        max_variance: float = MAX_NEUTRAL_VARIANCE,
        down_rate: float = 0.5,
        up_rate: float = UP_RATE,
        memory: float = NEUTRAL_MEMORY,
        max_rise: float = MAX_RELAXED_RISE,
    ) -> None:
        if window < 2:
            raise ValueError(f'window must be at least 2 frames, got {window}')
        for name, rate in (('down_rate', down_rate), ('up_rate', up_rate)):
            if not 0.0 < rate <= 1.0:
                raise ValueError(f'{name} must lie in (0, 1], got {rate}')
        if not memory >= 0.0:
            raise ValueError(f'memory must be at least 0 s, got {memory}')
        if not max_rise >= 0.0:
            raise ValueError(f'max_rise must be at least 0, got {max_rise}')
        self.window, self.interval, self.max_variance = window, interval, max_variance
        self.down_rate, self.up_rate, self.memory = down_rate, up_rate, memory
        self.max_rise = max_rise
        self.neutral: np.ndarray | None = None
        self._still: deque[tuple[float, float, np.ndarray]] = deque()  # (t, pose sum, pose)
        self._frames: list[np.ndarray] = []
        self._last_time: float | None = None

    def update(self, t: float, raw: np.ndarray) -> bool:
        """Feed one raw frame at time t (s); True when the neutral changed."""
        if self._last_time is not None and t - self._last_time < self.interval - 1e-6:
            return False
        if self._last_time is not None and t - self._last_time > 3 * self.interval:
            self._frames.clear()  # a gap: frames around it are not one still moment
        self._last_time = t
        self._frames.append(np.asarray(raw, dtype=np.float64))
        if len(self._frames) < self.window:
            return False
        frames, self._frames = np.stack(self._frames), []
        try:
            pose = neutral_from_frames(frames, self.max_variance)
        except CalibrationError:
            return False  # moving: not a neutral candidate
        # "Lower" is judged on the whole pose, not shape by shape: an expression lowers some
        # shapes (a smile lowers mouthFrown, looking up lowers eyeLookDown), and a per-shape
        # rule pulled the neutral fast toward those, wrong, values.
        level = float(pose.sum())
        self._still.append((t, level, pose))
        while self._still[0][0] < t - self.memory:
            self._still.popleft()
        if self.neutral is None:
            self.neutral = pose
            return True
        neutral = self.neutral
        if self._relaxed(pose, neutral) and level < float(neutral.sum()):
            self.neutral = neutral + self.down_rate * (pose - neutral)   # once, quickly
        elif not any(self._relaxed(still, neutral) for _, _, still in self._still):
            # slowly, toward the lowest recent face, never past it
            _, _, lowest = min(self._still, key=lambda still: still[1])
            self.neutral = neutral + self.up_rate * (lowest - neutral)
        return not np.array_equal(self.neutral, neutral)

    def _relaxed(self, pose: np.ndarray, neutral: np.ndarray) -> bool:
        """Whether `pose` is as relaxed as `neutral`: no higher in total, and no shape above
        the neutral's by more than `max_rise`."""
        return bool(pose.sum() <= neutral.sum() + 1e-12
                    and (pose - neutral).max() <= self.max_rise)
