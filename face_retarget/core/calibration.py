"""User calibration (paper, III-D): a neutral face from 10 frames over one second.

targets = raw - neutral, clipped to [0, 1]. A neutral is refused when the frames moved: their
per-blendshape variance must stay under a threshold.
"""

from __future__ import annotations

import numpy as np

CALIBRATION_FRAMES = 10
CALIBRATION_INTERVAL = 0.1       # seconds between calibration frames
MAX_NEUTRAL_VARIANCE = 2e-3      # per blendshape; a still face varies far less


class CalibrationError(ValueError):
    """Calibration refused; the message says why."""


def calibrate(raw: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """Calibrated blendshapes: raw minus a neutral (robot default or user), clipped to [0, 1]."""
    return np.clip(np.asarray(raw, dtype=np.float64) - np.asarray(neutral, dtype=np.float64), 0, 1)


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
        from face_retarget.core.arkit import ARKIT_NAMES

        name = ARKIT_NAMES[worst] if frames.shape[1] == len(ARKIT_NAMES) else f'#{worst}'
        raise CalibrationError(
            f'face moved during calibration: variance of {name} is {variance[worst]:.2g} '
            f'(threshold {max_variance:.2g}); hold a neutral face and try again'
        )
    return frames.mean(axis=0)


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
    return np.abs(times[None, :] - wanted[:, None]).argmin(axis=1)
