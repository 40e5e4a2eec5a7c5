"""Reading a face that moves in time: one settled reading per command, and the robot time it took.

A face with the timed protocol (`face.backend.TimedFace`: `camera_rate`, `apply`, `read`) is
sampled one command at a time: send it, read camera frames until the face has come to rest
(`data.settle`; with `settle='predict'` until the approach to rest can be extrapolated; for
`settle='fixed'` until `settle_time` has passed, as the paper does), record the reading. The
face's own clock measures the robot time honestly, also when a simulator runs faster than real
time.

Faults stop the collection with a `SettleError` that names the face: a clock that goes
backwards, and a camera that stalls (no new frame within 2 x settle_time, by the face's clock
or the wall clock: a real camera's `read` blocks). A frame with NaN or inf is dropped with a
warning and the next one is awaited.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from face_retarget.data.settle import (
    CALIBRATION_SAMPLES,
    DEFAULT_FRAMES,
    DEFAULT_SETTLE,
    REST_FRAMES,
    SETTLE_MODES,
    SettleDetector,
    SettleError,
    camera_noise,
    decay_time_constant,
    onset_time,
    prediction_frames,
    window_for,
)
from face_retarget.face import arkit
from face_retarget.face.backend import FaceBackend, TimedFace, face_name, has_observe, is_timed
from face_retarget.face.robot import RobotDescription

Warn = Callable[[str], None]


class _Watchdog:
    """Runs jobs in a thread of its own and waits for each with a timeout, so that a camera
    whose `read()` never returns is noticed instead of blocking the collection forever. One
    job per sample (not per frame) keeps the hand-overs cheap."""

    def __init__(self, face: TimedFace) -> None:
        self.face = face
        self._jobs: queue.SimpleQueue[Callable[[], object] | None] = queue.SimpleQueue()
        self._results: queue.SimpleQueue[tuple[bool, object]] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, daemon=True, name='face-watchdog')
        self._thread.start()

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                self._results.put((True, job()))
            except BaseException as exc:  # handed to the waiting thread, raised there
                self._results.put((False, exc))

    def run(self, job: Callable[[], object], timeout: float) -> object:
        self._jobs.put(job)
        try:
            ok, value = self._results.get(timeout=timeout)
        except queue.Empty:
            raise SettleError(f'{face_name(self.face)}: the camera stalled: no frame within '
                              f'{timeout:.1f} s') from None
        if not ok:
            raise value  # type: ignore[misc]  # the job's own exception
        return value

    def close(self) -> None:
        self._jobs.put(None)


@dataclass
class SettleStats:
    """What the settling cost: per-sample settle times and the robot time of this run."""

    mode: str
    settle_times: list[float] = field(default_factory=list)
    capped: int = 0
    dead_time: float = 0.0
    time_constant: float = 0.0           # the slowest decay seen while calibrating
    window: int = 0                      # frames of the stillness test
    predict_frames: int = 0              # frames of the tail fit (settle 'predict'; 0: none)
    predicted: int = 0                   # samples recorded from the extrapolated tail
    noise_median: float = 0.0
    first_command: float | None = None   # face clock
    last_frame: float | None = None

    @property
    def robot_seconds(self) -> float:
        """Face-clock seconds from this run's first command to its last frame read."""
        if self.first_command is None or self.last_frame is None:
            return 0.0
        return self.last_frame - self.first_command


class TimedSampler:
    """Settled readings from a timed face, one command at a time."""

    def __init__(self, face: TimedFace, robot: RobotDescription, settle: str = DEFAULT_SETTLE,
                 settle_time: float | None = None, warn: Warn | None = None) -> None:
        if settle not in SETTLE_MODES:
            raise ValueError(f'settle must be one of {SETTLE_MODES}, got {settle!r}')
        rate = float(face.camera_rate)
        if not (math.isfinite(rate) and rate > 0):
            raise SettleError(f'{face_name(face)}: camera_rate must be a positive number, got {rate!r}')
        self.face, self.robot = face, robot
        self.cap = robot.settle_time if settle_time is None else float(settle_time)
        if not self.cap > 0:
            raise ValueError(f'settle_time must be positive for a timed face, got {self.cap}')
        self.warn = warn or (lambda text: None)
        self.stats = SettleStats(settle)
        self._stall = 2.0 * self.cap
        self._watchdog = _Watchdog(face)
        self._last_t: float | None = None
        self._paused = False      # the caller paused between batches: no stall to judge
        self._detector: SettleDetector | None = None
        self._before: np.ndarray | None = None
        self._onsets: list[float] = []
        self._taus: list[float] = []
        self._samples = 0

    # ---- frames ------------------------------------------------------------------------------
    def _frame(self) -> tuple[float, np.ndarray]:
        """The next valid frame; SettleError if the clock goes backwards or frames stop."""
        waited_since = time.monotonic()
        while True:
            t_raw, raw = self.face.read()
            t, frame = float(t_raw), np.asarray(raw, dtype=np.float64)
            if time.monotonic() - waited_since > self._stall:
                raise SettleError(f'{face_name(self.face)}: the camera stalled: no frame within '
                                  f'{self._stall:.1f} s')
            if self._last_t is not None:
                if t <= self._last_t:
                    raise SettleError(f'{face_name(self.face)}: the face clock went backwards or '
                                      f'repeated a frame ({t:.6f} s after {self._last_t:.6f} s)')
                if t - self._last_t > self._stall and not self._paused:
                    raise SettleError(f'{face_name(self.face)}: the camera stalled: '
                                      f'{t - self._last_t:.2f} s between frames')
            self._last_t, self._paused = t, False
            if frame.shape != (arkit.NUM_BLENDSHAPES,) or not np.isfinite(frame).all():
                self.warn(f'{face_name(self.face)}: dropped a frame at {t:.3f} s '
                          f'({"NaN or inf" if frame.size == arkit.NUM_BLENDSHAPES else frame.shape})')
                if time.monotonic() - waited_since > self._stall:
                    raise SettleError(f'{face_name(self.face)}: no valid frame for '
                                      f'{self._stall:.1f} s')
                continue
            self.stats.last_frame = t
            return t, np.minimum(np.maximum(frame, 0.0), 1.0)

    def _send(self, commands: np.ndarray) -> float:
        """Apply a command; the face-clock time it took effect (the face's own answer if it
        gives one, else the time of the last frame read)."""
        last = self._last_t if self._last_t is not None else self._frame()[0]
        applied = self.face.apply(np.asarray(commands, dtype=np.float64))
        sent_at = float(applied) if isinstance(applied, (int, float)) else last
        if self.stats.first_command is None:
            self.stats.first_command = sent_at
        return sent_at

    def _read_until(self, done: Callable[[float, np.ndarray], bool]
                    ) -> tuple[list[float], list[np.ndarray]]:
        times, frames = [], []
        while True:
            t, frame = self._frame()
            times.append(t)
            frames.append(frame)
            if done(t, frame):
                return times, frames

    def _read_for(self, sent_at: float, seconds: float) -> tuple[list[float], list[np.ndarray]]:
        """Frames until `seconds` have passed since `sent_at` (the fixed wait)."""
        return self._read_until(lambda t, _frame: t - sent_at >= seconds)

    # ---- the rest pose -----------------------------------------------------------------------
    def start(self) -> np.ndarray:
        """Rest, wait settle_time, then REST_FRAMES frames: the robot default (the mean of the
        first DEFAULT_FRAMES) and the camera noise."""
        budget = self.cap + self._stall * (REST_FRAMES + 2) + 1.0
        return self._watchdog.run(self._start, budget)  # type: ignore[return-value]

    def _start(self) -> np.ndarray:
        sent_at = self._send(self.robot.rest)
        self._read_for(sent_at, self.cap)
        rest = np.stack([self._frame()[1] for _ in range(REST_FRAMES)])
        sigma = camera_noise(rest)
        self.stats.noise_median = float(np.median(sigma))
        self._detector = SettleDetector(sigma, cap=self.cap)
        self._before = rest[-2:].mean(axis=0)
        return np.asarray(rest[:DEFAULT_FRAMES].mean(axis=0), dtype=np.float64)

    # ---- samples -----------------------------------------------------------------------------
    def readings(self, commands: np.ndarray) -> Iterator[np.ndarray]:
        """One settled reading (52,) per command row, in order."""
        if self._detector is None:
            self.start()
        # Between batches the caller may have worked for a while (an active strategy trains):
        # the first gap is its pause, not the camera's.
        self._paused = True
        # A sample reads for at most settle_time, then a frame; any more is a stall.
        budget = self.cap + self._stall + 1.0
        for row in np.atleast_2d(commands):
            yield self._watchdog.run(lambda row=row: self._sample(row), budget)  # type: ignore[misc]

    def _sample(self, row: np.ndarray) -> np.ndarray:
        """Apply one command and read the face until it settles; the reading recorded."""
        assert self._detector is not None and self._before is not None
        sent_at = self._send(row)
        calibrating = self.stats.mode != 'fixed' and self._samples < CALIBRATION_SAMPLES
        if self.stats.mode == 'fixed' or calibrating:
            times, frames = self._read_for(sent_at, self.cap)
            reading = frames[-1]
            if calibrating:
                self._calibrate(np.array(times), np.stack(frames), sent_at)
        else:
            self._detector.start(sent_at, self._before)
            times, _ = self._read_until(self._detector.feed)
            reading = self._detector.reading()
            self.stats.capped += int(self._detector.capped)
            self.stats.predicted += int(self._detector.predicted)
        self.stats.settle_times.append(times[-1] - sent_at)
        self._before = reading
        self._samples += 1
        return reading

    def _calibrate(self, times: np.ndarray, frames: np.ndarray, sent_at: float) -> None:
        """Learn the dead time and the time scale from a sample read for the full cap."""
        assert self._detector is not None and self._before is not None
        sigma = self._detector.sigma
        onset = onset_time(times, frames, self._before, sigma, sent_at)
        if onset is not None:
            self._onsets.append(onset)
        final = frames[-min(10, len(frames)):].mean(axis=0)
        tau = decay_time_constant(times, frames, sigma, final)
        if tau is not None:
            self._taus.append(tau)
        if self._samples == CALIBRATION_SAMPLES - 1:
            # The latest first motion seen: nothing is judged before it. The slow end of the
            # decays seen (their upper quartile: one fit is noisy) sizes the window.
            self._detector.dead_time = max(self._onsets, default=0.0)
            self.stats.dead_time = self._detector.dead_time
            self.stats.time_constant = (float(np.percentile(self._taus, 75)) if self._taus
                                        else 0.0)
            period = 1.0 / float(self.face.camera_rate)
            self._detector.resize(window_for(self.stats.time_constant, period))
            self.stats.window = self._detector.window
            if self.stats.mode == 'predict':
                tail_frames = prediction_frames(self.stats.time_constant, period)
                self._detector.predict(self.stats.time_constant, tail_frames)
                self.stats.predict_frames = tail_frames

    def close(self) -> None:
        """End the watchdog thread."""
        self._watchdog.close()


class SettledFace:
    """The settled protocol (`observe`) for a face that has only the timed one: each row is
    applied and read once the face has come to rest (`settle`: 'auto', 'predict' or 'fixed')."""

    def __init__(self, face: TimedFace, robot: RobotDescription, settle: str = DEFAULT_SETTLE,
                 settle_time: float | None = None, warn: Warn | None = None) -> None:
        self.face = face
        self.name = face_name(face)
        self.sampler = TimedSampler(face, robot, settle, settle_time, warn)

    def observe(self, commands: np.ndarray) -> np.ndarray:
        """Settled readings (N, 52), one row at a time."""
        return np.stack(list(self.sampler.readings(np.atleast_2d(commands))))

    def close(self) -> None:
        """End the sampler and close the face, if it can be closed."""
        self.sampler.close()
        close = getattr(self.face, 'close', None)
        if callable(close):
            close()


def settled(face: object, robot: RobotDescription, settle: str = DEFAULT_SETTLE,
            settle_time: float | None = None, warn: Warn | None = None) -> FaceBackend:
    """A backend with `observe`: the face itself if it has it, else `SettledFace` over it."""
    if has_observe(face):
        return face  # type: ignore[return-value]
    if not is_timed(face):
        raise ValueError(f'{face_name(face)} has neither observe() nor the timed protocol')
    return SettledFace(face, robot, settle, settle_time, warn)  # type: ignore[arg-type]
