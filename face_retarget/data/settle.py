"""When has a face come to rest? Settle detection on a camera's frames, judged against its noise.

The paper waits a fixed 1 s after every command although the face needs under 0.1 s. Here the
camera itself says when the face has stopped moving:

1. **Noise at rest.** With the face at rest, the spread of each blendshape over a few dozen
   frames is the camera's noise, sigma_i (floored, so a noise-free simulator still works; a
   shape clipped at 0 or 1 at rest gets the median of the others, its own spread there being
   a fraction of the noise it shows elsewhere).
2. **Dead time.** Nothing can be seen to move before the command has travelled through the
   valves and the camera (transport delay + camera latency), so frames right after a command
   look still although the face has not started. The first samples of a run are read for the
   full `settle_time`; the latest moment any of them first showed motion (a shape leaving its
   previous value by more than ONSET_Z sigma) is the dead time, and no sample is judged before
   it has passed.
3. **Time scale.** The same samples show how the face approaches rest: the slowest decay
   time constant tau of the residual (the largest |reading - final reading| / sigma over the
   shapes, fitted where it is well above the noise). A slow face needs a longer look to tell a
   crawl from stillness, so the window is sized from tau (`window_for`).
4. **Stillness.** After the dead time, the newest `window` frames are split into an older and
   a newer half; the face is at rest when no blendshape's half-means differ by more than
   STILL_Z standard errors of that difference, in CONFIRM_FRAMES windows in a row (one
   window can look still at the turning point of an overshoot). The reading recorded is the
   newer half's mean. Stillness counts only once the face has been seen to move (a shape left its previous
   value by ONSET_Z sigma), or NO_MOTION_FACTOR dead times have passed without motion (a
   command that changes nothing visible): a late start, such as a network hiccup on the way to
   the robot, is waited for rather than mistaken for rest.
   With an exponential tail of time constant tau, a window from `window_for` passes only once
   the residual is below about RESIDUAL_Z sigma.
5. `settle_time` stays the cap: a face that never comes to rest is read at the cap, and the
   sample is counted as capped.
6. **Prediction** (`predict`, beyond the paper: the lag is learnt, so the reading need not wait
   for rest). A first-order tail y(t) = a + b exp(-(t - t0) / tau), with tau the measured time
   scale, is fitted per shape to the newest `prediction_frames` frames; its asymptote a is the
   settled reading. It is recorded once the fit explains the frames (every shape's residual
   within the camera noise: PREDICT_CHI2) and at most PREDICT_LEFT_Z sigma of motion is left to
   extrapolate, in CONFIRM_FRAMES windows in a row. So a face seen to move some other way (a
   fast ramp, an overshoot, two time scales at once) is not extrapolated until the frames look
   like a tail again, and what is extrapolated is a few sigma at most. The window is as long as it
   takes for the extrapolated reading to be no noisier than one camera frame (PREDICT_MAX_SE),
   which is what a fixed wait records. The stillness test of 4 still runs beside it.
   What it assumes: the last part of every approach is first-order. A slow ramp (a
   rate-limited part moving at a few sigma per frame) or a part that starts late (skin play)
   can look like a tail to a short window and be recorded a few sigma early; so `predict` is
   asked for, not the default: `auto` waits for rest on any face.

A frame with NaN/inf is dropped (the caller warns) and the next one is awaited.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

SETTLE_MODES = ('fixed', 'auto', 'predict')
DEFAULT_SETTLE = 'auto'     # a timed face's mode unless told otherwise
REST_FRAMES = 30          # frames at rest to measure the camera noise (the first 10: the default)
DEFAULT_FRAMES = 10       # the robot default: the mean of 10 frames at rest (either protocol)
ONSET_Z = 6.0             # a shape that moved this many sigma has certainly moved
NO_MOTION_FACTOR = 3.0    # no visible motion after this many dead times: nothing will move
STILL_Z = 3.5             # half-means differing less than this many standard errors: at rest
CONFIRM_FRAMES = 2        # consecutive windows that must agree: a turning point of an
                          # overshoot, or noise, can make a single window look still
CALIBRATION_SAMPLES = 12  # samples read for the full settle_time: dead time and time scale
RESIDUAL_Z = 4.0          # the motion left when the window says "at rest", in sigma (an upper bound)
TAIL_RANGE = (10.0, 1e3)  # residuals (in sigma) where a tail's decay is measured: above the
                          # noise of a maximum over 52 shapes, below a move's first frames
MIN_SIGMA = 1e-4          # absolute floor of the noise estimate (a noise-free simulator)
SIGMA_FLOOR_FRACTION = 0.2   # ... and relative to the median shape's noise
CLIP_EPS = 1e-9           # a reading this close to 0 or 1 was clipped by the camera
CLIPPED_FRACTION = 0.1    # a shape clipped in more frames than this shows clipped noise
PREDICT_LEFT_Z = 3.0      # predict: at most this much motion (sigma) is left to extrapolate:
                          # what one frame's noise spans, so a mistaken tail costs about what a
                          # noisy frame would (6 cost 2.3% BD on other20's robot targets, 3: 0.6%)
PREDICT_CHI2 = 8.0        # predict: a shape's tail-fit residual, chi-square per degree of
                          # freedom, above which the frames are not a first-order tail (at 2
                          # degrees of freedom pure noise passes all 52 shapes 98% of the time)
PREDICT_MAX_SE = 1.1      # predict: the extrapolated reading's noise in sigma (a frame's: 1)
PREDICT_MAX_FRAMES = 12   # predict: a tail this slow for the camera is left to the stillness test


class SettleError(RuntimeError):
    """A face whose frames cannot be settled on (clock backwards, stalled camera)."""


def camera_noise(frames: np.ndarray) -> np.ndarray:
    """Per-blendshape noise (B,) from frames of a face at rest (K, B), floored.

    A shape that sits at 0 (or 1) at rest shows clipped noise, a fraction of what it shows
    elsewhere, which would make every other pose look restless: such a shape gets the median
    noise of the shapes that were not clipped.
    """
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[0] < 3:
        raise ValueError(f'need at least 3 frames at rest to measure noise, got {frames.shape}')
    sigma = frames.std(axis=0, ddof=1)
    clipped = ((frames <= CLIP_EPS) | (frames >= 1.0 - CLIP_EPS)).mean(axis=0) > CLIPPED_FRACTION
    if (~clipped).any():
        sigma = np.where(clipped, np.median(sigma[~clipped]), sigma)
    floor = max(MIN_SIGMA, SIGMA_FLOOR_FRACTION * float(np.median(sigma)))
    return np.asarray(np.maximum(sigma, floor), dtype=np.float64)


def onset_time(times: np.ndarray, frames: np.ndarray, before: np.ndarray, sigma: np.ndarray,
               sent_at: float) -> float | None:
    """Seconds from `sent_at` to the first frame that left `before` by ONSET_Z sigma, or None."""
    moved = (np.abs(np.asarray(frames) - before) / sigma).max(axis=1) > ONSET_Z
    hits = np.flatnonzero(moved)
    return None if hits.size == 0 else float(times[hits[0]] - sent_at)


def decay_time_constant(times: np.ndarray, frames: np.ndarray, sigma: np.ndarray,
                        final: np.ndarray) -> float | None:
    """The time constant (s) of the residual's exponential approach to `final`, or None.

    The residual is the largest |frame - final| / sigma over the shapes; log(residual) is
    fitted against time where it lies in TAIL_RANGE (the tail, well above the noise).
    """
    residual = (np.abs(np.asarray(frames) - final) / sigma).max(axis=1)
    tail = (residual > TAIL_RANGE[0]) & (residual < TAIL_RANGE[1])
    # Only the approach: from the largest residual on (before it, the face had not started).
    peak = int(np.argmax(residual))
    tail[:peak] = False
    if tail.sum() < 3:
        return None
    slope = np.polyfit(np.asarray(times)[tail], np.log(residual[tail]), 1)[0]
    return float(-1.0 / slope) if slope < 0 else None


def window_for(tau: float, frame_period: float) -> int:
    """Frames (even, >= 4) whose half-means tell a tail of time constant tau from stillness.

    Over two halves of h frames the tail moves by about r h dt / tau, and the test allows
    STILL_Z sigma sqrt(2 / h): it passes once r < STILL_Z sqrt(2) tau / (dt h^1.5). Solving
    for r <= RESIDUAL_Z gives h.
    """
    if not tau > 0:
        return 4
    h = (STILL_Z * np.sqrt(2.0) * tau / (RESIDUAL_Z * frame_period)) ** (2.0 / 3.0)
    return int(max(2, np.ceil(h))) * 2


def tail_prediction(times: np.ndarray, frames: np.ndarray, sigma: np.ndarray, tau: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit y = a + b exp(-(t - t0) / tau) per shape to frames (K >= 3, B) at `times` (K,).

    Returns the asymptote a (B,), the motion still left after the newest frame
    |b exp(-(t_K - t0) / tau)| / sigma (B,), and each shape's residual chi-square per degree
    of freedom (B,), the residuals in units of sigma.
    """
    times, frames = np.asarray(times, dtype=np.float64), np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[0] < 3 or times.shape != (frames.shape[0],):
        raise ValueError(f'need at least 3 frames (K, B) and K times, got {frames.shape} and '
                         f'{times.shape}')
    if not tau > 0:
        raise ValueError(f'tau must be positive, got {tau}')
    design = _tail_design(times - times[0], tau)
    coef, *_ = np.linalg.lstsq(design, frames, rcond=None)          # (2, B)
    residual = (frames - design @ coef) / sigma
    chi2 = (residual ** 2).sum(axis=0) / (frames.shape[0] - 2)
    left = np.abs(coef[1] * design[-1, 1]) / sigma
    return coef[0], left, chi2


def _tail_design(elapsed: np.ndarray, tau: float) -> np.ndarray:
    """The tail fit's design matrix (K, 2): a constant and exp(-elapsed / tau)."""
    decay = np.exp(-elapsed / tau)
    return np.stack([np.ones_like(decay), decay], axis=1)


def tail_noise(frames: int, frame_period: float, tau: float) -> float:
    """Noise of `tail_prediction`'s asymptote from `frames` evenly spaced frames, in sigma."""
    design = _tail_design(np.arange(frames) * frame_period, tau)
    return float(np.sqrt(np.linalg.inv(design.T @ design)[0, 0]))


def prediction_frames(tau: float, frame_period: float) -> int:
    """Frames of the tail fit: the fewest (>= 4: two degrees of freedom to judge the fit) whose
    extrapolated reading is no noisier than PREDICT_MAX_SE sigma; 0 (no prediction) for a
    tail too slow for the camera, or none measured."""
    if not tau > 0:
        return 0
    for frames in range(4, PREDICT_MAX_FRAMES + 1):
        if tail_noise(frames, frame_period, tau) <= PREDICT_MAX_SE:
            return frames
    return 0


@dataclass
class SettleDetector:
    """Feeds on one sample's frames; says when the face is at rest and what to record."""

    sigma: np.ndarray                 # (B,) camera noise at rest
    window: int = 4                   # frames compared (two halves)
    dead_time: float = 0.0            # s after the command before anything can be judged
    cap: float = 1.0                  # s: settle_time, read then whatever happens
    confirm: int = CONFIRM_FRAMES     # windows in a row that must look still
    tau: float = 0.0                  # s: the tail's time constant, for prediction
    predict_frames: int = 0           # frames of the tail fit (0: no prediction)
    _times: deque[float] = field(init=False, repr=False)
    _frames: deque[np.ndarray] = field(init=False, repr=False)
    _sent_at: float = field(init=False, default=0.0)
    _before: np.ndarray | None = field(init=False, default=None)
    _moved: bool = field(init=False, default=True)
    _passes: int = field(init=False, default=0)
    _tail_passes: int = field(init=False, default=0)
    _prediction: np.ndarray | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        if self.window < 2 or self.window % 2:
            raise ValueError(f'window must be an even number of frames >= 2, got {self.window}')
        if self.predict_frames and (self.predict_frames < 3 or not self.tau > 0):
            raise ValueError(f'prediction needs >= 3 frames and a positive tau, got '
                             f'{self.predict_frames} frames and tau {self.tau}')
        half = self.window // 2
        # Standard error of a difference of two means of `half` frames, per shape.
        self._threshold = STILL_Z * self.sigma * np.sqrt(2.0 / half)
        keep = max(self.window, self.predict_frames)
        self._times = deque(maxlen=keep)
        self._frames = deque(maxlen=keep)

    def resize(self, window: int) -> None:
        """Use another window (after the time scale has been measured)."""
        self.window = window
        self.__post_init__()

    def predict(self, tau: float, frames: int) -> None:
        """Record the extrapolated tail (`tail_prediction`) from `frames` frames with time
        constant tau once it explains them; frames 0 turns prediction off."""
        self.tau, self.predict_frames = float(tau), int(frames)
        self.__post_init__()

    def start(self, sent_at: float, before: np.ndarray | None = None) -> None:
        """A new command was sent at face time `sent_at`; `before` is the face before it."""
        self._sent_at = sent_at
        self._before = before
        self._moved = before is None
        self._passes = self._tail_passes = 0
        self._prediction = None
        self._times.clear()
        self._frames.clear()

    def feed(self, t: float, frame: np.ndarray) -> bool:
        """One frame; True once the face is judged at rest (or the cap is reached)."""
        elapsed = t - self._sent_at
        if elapsed < self.dead_time:
            return False       # it cannot have moved yet: these frames say nothing
        self._times.append(t)
        self._frames.append(frame)
        if elapsed >= self.cap:
            return True
        if not self._moved and self._before is not None:
            self._moved = bool((np.abs(frame - self._before) / self.sigma).max() > ONSET_Z)
        if not self._moved and elapsed < NO_MOTION_FACTOR * max(self.dead_time, 1e-3):
            return False       # not started yet: a still face here says nothing either
        frames = list(self._frames)
        if self.predict_frames and len(frames) >= self.predict_frames:
            k = self.predict_frames
            asymptote, left, chi2 = tail_prediction(np.asarray(list(self._times)[-k:]),
                                                    np.stack(frames[-k:]), self.sigma, self.tau)
            tail = bool((chi2 <= PREDICT_CHI2).all() and (left <= PREDICT_LEFT_Z).all())
            self._tail_passes = self._tail_passes + 1 if tail else 0
            if self._tail_passes >= self.confirm:
                self._prediction = np.minimum(np.maximum(asymptote, 0.0), 1.0)
                return True
        if len(frames) < self.window:
            return False
        half = self.window // 2
        stack = np.stack(frames[-self.window:])
        change = np.abs(stack[half:].mean(axis=0) - stack[:half].mean(axis=0))
        self._passes = self._passes + 1 if (change <= self._threshold).all() else 0
        return self._passes >= self.confirm

    @property
    def capped(self) -> bool:
        """Whether the last sample was read at the cap, not judged at rest."""
        return bool(self._times) and self._times[-1] - self._sent_at >= self.cap

    @property
    def predicted(self) -> bool:
        """Whether the last sample's reading is the extrapolated tail, not a mean of frames."""
        return self._prediction is not None

    def reading(self) -> np.ndarray:
        """What to record: the extrapolated tail if it was recorded from one, else the mean
        of the newer half of the window (fewer at the cap)."""
        if self._prediction is not None:
            return self._prediction.copy()
        if not self._frames:
            raise RuntimeError('no frame was fed after the dead time')
        half = max(1, min(self.window // 2, len(self._frames)))
        return np.asarray(np.stack(list(self._frames)[-half:]).mean(axis=0), dtype=np.float64)

