"""live.calibration: the neutral of a take's first second and automatic neutral tracking."""

from pathlib import Path

import numpy as np
import pytest

from face_retarget.data.livelink import read_livelink_csv
from face_retarget.face import arkit
from face_retarget.live.calibration import (
    CalibrationError,
    NeutralTracker,
    calibration_frame_indices,
    take_neutral,
)

TAKE = Path('data/human-arkit/alex_rom_3.csv')   # in the shared data


@pytest.mark.data
def test_take_neutral_is_the_checked_mean_of_the_first_second(shared):
    rec = read_livelink_csv(shared / TAKE)
    idx = calibration_frame_indices(rec.times)
    np.testing.assert_allclose(take_neutral(rec.times, rec.blendshapes),
                               rec.blendshapes[idx].mean(axis=0))
    with pytest.raises(CalibrationError, match='face moved'):
        take_neutral(rec.times, rec.blendshapes, start=30.0)   # mid range-of-motion


def _still(level: np.ndarray, rng, n=10):
    return [level + rng.normal(0, 0.005, 52) for _ in range(n)]


def test_neutral_tracker_follows_relaxed_face_not_expressions():
    rng = np.random.default_rng(0)
    neutral = np.full(52, 0.1)
    smile = neutral.copy()
    smile[arkit.blendshape_index('mouthSmileLeft')] = 0.8
    tracker = NeutralTracker(up_rate=0.05, down_rate=0.5)
    t = 0.0
    for frame in _still(neutral, rng):
        tracker.update(t, frame)
        t += 0.1
    np.testing.assert_allclose(tracker.neutral, neutral, atol=0.01)
    # Moving frames never count; a held smile only creeps in slowly.
    for _ in range(30):
        tracker.update(t, rng.uniform(0, 1, 52))
        t += 0.1
    np.testing.assert_allclose(tracker.neutral, neutral, atol=0.01)
    for frame in _still(smile, rng):
        tracker.update(t, frame)
        t += 0.1
    i = arkit.blendshape_index('mouthSmileLeft')
    assert tracker.neutral[i] < 0.15
    # A new user with a lower resting face is adopted quickly.
    lower = np.full(52, 0.02)
    for _ in range(4):
        for frame in _still(lower, rng):
            tracker.update(t, frame)
            t += 0.1
    assert np.abs(tracker.neutral - lower).max() < 0.06


def test_neutral_tracker_ignores_frames_too_close_or_after_gaps():
    tracker = NeutralTracker(window=3, interval=0.1)
    assert not tracker.update(0.0, np.zeros(52))
    assert not tracker.update(0.05, np.ones(52))   # too soon: skipped
    assert not tracker.update(0.1, np.zeros(52))
    assert not tracker.update(5.0, np.zeros(52))   # a gap restarts the window
    assert tracker.neutral is None
    assert not tracker.update(5.1, np.zeros(52))
    assert tracker.update(5.2, np.zeros(52))
    np.testing.assert_allclose(tracker.neutral, 0.0)
