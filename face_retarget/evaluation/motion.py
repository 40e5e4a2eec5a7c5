"""What a person sees of a face that moves in time: motion to mimic, tracking, lag, jitter.

These work on recorded time series, whatever recorded them (the live benchmark records the
real graph: the phone's send times and the camera frames of the face), and on any clock, as
long as one clock stamps both series:

* `motion_to_mimic`: the time from the phone's step to a new expression until the face's
  reading has covered `fraction` (90%) of its way from the old expression's reading to the
  new one's, judged along that way over the robot's blendshapes;
* `tracking`: at every camera frame, the BD between what the phone sends at that moment
  (shifted by a trial lag) and what the face shows, and the lag that minimises it;
* `score_stream`: `tracking` of raw phone frames against raw camera frames, each calibrated
  with its own neutral, the frames stamped a given latency before they arrived;
* `jitter`: mean |change| of the applied commands per control tick, in actuator units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from face_retarget.evaluation.metrics import blendshape_distance
from face_retarget.face.arkit import calibrate

DEFAULT_FRACTION = 0.9
DEFAULT_LAGS = tuple(np.round(np.arange(0.0, 0.3001, 1 / 120), 6))  # s, half-frame steps at 60 Hz


def _progress(readings: NDArray[np.float64], before: NDArray[np.float64],
              after: NDArray[np.float64], indices: ArrayLike | None) -> NDArray[np.float64]:
    """How far along the way from `before` to `after` each reading is (0: before, 1: after)."""
    sel = slice(None) if indices is None else np.asarray(indices, dtype=np.int64)
    way = (after - before)[sel]
    length = float(way @ way)
    if length <= 0:
        raise ValueError('the two expressions read the same: no way to cover')
    progress: NDArray[np.float64] = (readings[:, sel] - before[sel]) @ way / length
    return progress


def motion_to_mimic(
    times: ArrayLike, readings: ArrayLike, step_time: float, before: ArrayLike,
    after: ArrayLike, *, fraction: float = DEFAULT_FRACTION, indices: ArrayLike | None = None,
) -> float | None:
    """Seconds from `step_time` until the reading first covers `fraction` of the way.

    `times` (N,) stamp the camera frames `readings` (N, 52) on the clock of `step_time`;
    `before` and `after` are the face's readings at rest on the old and the new expression.
    None when the face never got there within the recording.
    """
    t = np.asarray(times, dtype=np.float64)
    r = np.atleast_2d(np.asarray(readings, dtype=np.float64))
    if t.shape != (r.shape[0],):
        raise ValueError(f'{t.shape[0]} times for {r.shape[0]} readings')
    later = t >= step_time
    progress = _progress(r[later], np.asarray(before, dtype=np.float64),
                         np.asarray(after, dtype=np.float64), indices)
    reached = np.flatnonzero(progress >= fraction)
    return None if reached.size == 0 else float(t[later][reached[0]] - step_time)


def held_values(sent_times: ArrayLike, sent: ArrayLike, at: ArrayLike) -> NDArray[np.float64]:
    """(M, B) the last value sent at or before each time in `at` (the first one before that)."""
    st = np.asarray(sent_times, dtype=np.float64)
    values = np.atleast_2d(np.asarray(sent, dtype=np.float64))
    if st.shape != (values.shape[0],) or st.size == 0:
        raise ValueError(f'{st.shape[0]} send times for {values.shape[0]} values')
    index = np.clip(np.searchsorted(st, np.asarray(at, dtype=np.float64), side='right') - 1,
                    0, st.size - 1)
    held: NDArray[np.float64] = values[index]
    return held


@dataclass(frozen=True)
class Tracking:
    """A streamed take as the face followed it: BD now, BD at the best lag, that lag."""

    bd_now: float          # mean BD between the phone's frame now and the face now
    bd_best_lag: float     # the same with the phone's frames shifted by `best_lag`
    best_lag: float        # s, the shift that minimises the mean BD
    frames: int            # camera frames scored
    # the scored frames' times and BD now, one each (for intervals over time)
    frame_times: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    bd_now_per_frame: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def to_json(self) -> dict[str, float]:
        """The figures as a JSON object."""
        return {'bd_now': self.bd_now, 'bd_best_lag': self.bd_best_lag,
                'best_lag_ms': 1000 * self.best_lag, 'frames': self.frames}


def tracking(
    sent_times: ArrayLike, sent: ArrayLike, frame_times: ArrayLike, frames: ArrayLike, *,
    indices: ArrayLike | None = None, lags: tuple[float, ...] = DEFAULT_LAGS,
) -> Tracking:
    """Score the face's frames (calibrated, (M, 52), at `frame_times`) against the phone's
    calibrated frames `sent` (at `sent_times`), now and at each trial lag."""
    ft = np.asarray(frame_times, dtype=np.float64)
    face = np.atleast_2d(np.asarray(frames, dtype=np.float64))
    st = np.asarray(sent_times, dtype=np.float64)
    inside = (ft >= st[0] + max(lags)) & (ft <= st[-1])   # every lag has a frame to compare
    if not inside.any():
        raise ValueError('no camera frame falls inside the streamed take')
    ft, face = ft[inside], face[inside]
    per_frame = [blendshape_distance(face, held_values(st, sent, ft - lag), indices)
                 for lag in lags]
    per_lag = [float(bd.mean()) for bd in per_frame]
    best = int(np.argmin(per_lag))
    return Tracking(per_lag[0], per_lag[best], float(lags[best]), int(ft.size), ft,
                    np.asarray(per_frame[0], dtype=np.float64))


def score_stream(camera: tuple[np.ndarray, np.ndarray], stream: tuple[np.ndarray, np.ndarray],
                 neutral: np.ndarray, robot_default: np.ndarray, indices: np.ndarray,
                 static: np.ndarray, shift: float) -> tuple[Tracking, np.ndarray]:
    """The tracking of a streamed take (its frames' send times and raw frames; the user's
    `neutral`) against the face's `camera` frames (arrival times, raw readings; calibrated
    with `robot_default`, scored over `indices`), each stamped `shift` s before it arrived;
    and `static` (one BD per frame sent) held at each scored frame."""
    sent_at, sent_raw = stream
    arrived, readings = camera
    at = np.asarray(arrived, dtype=np.float64) - shift
    inside = (at >= sent_at[0]) & (at < sent_at[-1] + 0.05)
    face = calibrate(readings[inside], robot_default)
    sent = calibrate(sent_raw, neutral)
    track = tracking(sent_at, sent, at[inside], face, indices=indices)
    static_at = held_values(sent_at, static[:, None], track.frame_times)[:, 0]
    return track, static_at


def jitter(applied: ArrayLike) -> float:
    """Mean |change| of the applied commands from one tick to the next, actuator units."""
    a = np.atleast_2d(np.asarray(applied, dtype=np.float64))
    if a.shape[0] < 2:
        raise ValueError('jitter needs at least two ticks')
    return float(np.abs(np.diff(a, axis=0)).mean())


def percentiles(values: list[float | None], qs: tuple[int, ...] = (50, 90)) -> dict[str, float]:
    """p50/p90... of the measured values in ms, and how many never got there ('missed')."""
    got = np.array([v for v in values if v is not None], dtype=np.float64)
    out = {f'p{q}_ms': float(1000 * np.percentile(got, q)) if got.size else float('nan')
           for q in qs}
    return out | {'n': float(got.size), 'missed': float(len(values) - got.size)}
