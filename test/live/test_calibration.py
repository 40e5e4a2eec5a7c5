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


class _Holder:
    """Feeds a tracker still poses, a second (10 frames at 0.1 s) at a time, on one clock."""

    def __init__(self, tracker: NeutralTracker, rng: np.random.Generator) -> None:
        self.tracker, self.rng, self.t = tracker, rng, 0.0

    def __call__(self, pose: np.ndarray, seconds: int) -> None:
        for _ in range(seconds):
            for frame in _still(pose, self.rng):
                self.tracker.update(self.t, frame)
                self.t += 0.1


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


@pytest.mark.data
def test_the_tracker_cites_the_papers_section_that_asks_for_automatic_calibration(shared):
    import re

    text = (shared / 'paper' / 'retargeting-paper.txt').read_text()
    section, subsection, where = None, None, None
    for line in text.splitlines():
        if m := re.match(r'^([IVX]+)\. [A-Z]', line):
            section, subsection = m.group(1), None
        elif m := re.match(r'^([A-H])\. [A-Z]', line):
            subsection = m.group(1)
        if 'automatically calibrate' in line:
            where = f'{section}-{subsection}' if subsection else section
    assert where == 'V-B'
    doc = NeutralTracker.__doc__ or ''
    assert f'({where}:' in doc and 'section VI' not in doc


def test_a_held_smile_that_lowers_some_shapes_does_not_pull_the_neutral_down():
    # ARKit's mouthFrown reads 0.2 at this person's rest and drops to 0.05 in a smile: the
    # smile is a more expressive pose as a whole, so the neutral creeps, never jumps, toward it
    rng = np.random.default_rng(1)
    frown, smile_shape = arkit.blendshape_index('mouthFrownLeft'), arkit.blendshape_index('mouthSmileLeft')
    neutral = np.full(52, 0.05)
    neutral[frown] = 0.2
    smile = neutral.copy()
    smile[frown], smile[smile_shape] = 0.05, 0.8
    tracker = NeutralTracker()
    t = 0.0
    for pose in (neutral, smile):
        for frame in _still(pose, rng):
            tracker.update(t, frame)
            t += 0.1
    assert tracker.neutral[frown] > 0.19 and tracker.neutral[smile_shape] < 0.07


def test_neutral_tracker_holds_the_lowest_recent_still_pose_then_follows_a_higher_rest():
    rng = np.random.default_rng(1)
    relaxed, higher = np.full(52, 0.1), np.full(52, 0.3)
    smile = relaxed.copy()
    i = arkit.blendshape_index('mouthSmileLeft')
    smile[i] = 0.8
    tracker = NeutralTracker(memory=5.0, up_rate=0.5)
    hold = _Holder(tracker, rng)
    hold(relaxed, 1)
    # A held smile is still, but not the lowest pose of the last 5 s: nothing creeps in, even at
    # an up_rate of 0.5 per still moment.
    hold(smile, 3)
    assert tracker.neutral[i] < 0.12
    # A new user with a higher resting face: held down while the relaxed pose is recent ...
    hold(higher, 1)
    np.testing.assert_allclose(tracker.neutral, relaxed, atol=0.02)
    # ... then followed once every lower pose is older than the memory.
    hold(higher, 10)
    np.testing.assert_allclose(tracker.neutral, higher, atol=0.02)
    with pytest.raises(ValueError, match='memory'):
        NeutralTracker(memory=-1.0)


def test_a_look_upward_lowers_the_total_but_is_not_a_more_relaxed_face():
    # looking up: eyeLookDown and eyeBlink fall more than eyeLookUp and eyeWide rise, so the
    # pose is lower in total; it is gaze, not rest, and must not pull the neutral down
    rng = np.random.default_rng(2)
    neutral = np.full(52, 0.05)
    down = [arkit.blendshape_index(n) for n in ('eyeLookDownLeft', 'eyeLookDownRight',
                                                'eyeBlinkLeft', 'eyeBlinkRight')]
    up = [arkit.blendshape_index(n) for n in ('eyeLookUpLeft', 'eyeLookUpRight')]
    neutral[down] = 0.3
    look_up = neutral.copy()
    look_up[down], look_up[up] = 0.05, 0.3
    assert look_up.sum() < neutral.sum()
    tracker = NeutralTracker(memory=5.0, up_rate=0.5)
    hold = _Holder(tracker, rng)
    hold(neutral, 1)
    hold(look_up, 2)
    np.testing.assert_allclose(tracker.neutral, neutral, atol=0.02)
    # a resting face partly higher than the old one (a new user) is still followed, slowly,
    # once no pose as relaxed as the neutral is recent
    hold(look_up, 10)
    np.testing.assert_allclose(tracker.neutral, look_up, atol=0.02)
    with pytest.raises(ValueError, match='max_rise'):
        NeutralTracker(max_rise=-0.1)
