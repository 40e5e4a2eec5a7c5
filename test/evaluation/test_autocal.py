"""evaluation.autocal: the button's neutral against one tracked on the fly, on made-up takes."""

from __future__ import annotations

import numpy as np
import pytest

from face_retarget.data.livelink import Recording
from face_retarget.evaluation.autocal import AUTO, BUTTON, NoNeutralError, calibrated_take
from face_retarget.face import arkit
from face_retarget.live.calibration import CalibrationError

RATE = 30.0
SMILE = arkit.blendshape_index('mouthSmileLeft')


def conversation(seconds: float = 40.0, seed: int = 0) -> Recording:
    """A still first 2 s at a person's neutral, then 3 s smiles and 2 s rests in turn."""
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, seconds, 1.0 / RATE)
    neutral = np.full(52, 0.05)
    neutral[arkit.blendshape_index('eyeBlinkLeft')] = 0.3     # small eyes: the paper's example
    frames = np.repeat(neutral[None], times.size, axis=0) + rng.normal(0, 1e-3, (times.size, 52))
    phase = (times - 2.0) % 5.0
    smiling = (times >= 2.0) & (phase < 3.0)
    frames[smiling, SMILE] += 0.6 * np.sin(np.pi * phase[smiling] / 3.0)
    return Recording(times, np.clip(frames, 0, 1), 'conversation.csv')


def test_button_gives_the_frames_minus_the_first_seconds_neutral():
    take = calibrated_take(conversation(), BUTTON, samples=100)
    assert take.retargeted.all() and take.given is take.reference
    assert take.reference.shape == (100, 52) and take.times[0] > 0.9
    # the person's small eyes are calibrated away; the smiles remain
    assert take.reference[:, arkit.blendshape_index('eyeBlinkLeft')].max() < 0.01
    assert take.reference[:, SMILE].max() > 0.5


def test_auto_tracks_the_neutral_on_the_fly_and_matches_the_button_on_a_conversation():
    take = calibrated_take(conversation(), AUTO, samples=100)
    assert take.calibration == AUTO and take.first_neutral == pytest.approx(0.9, abs=0.05)
    assert take.updates >= 3                     # every rest moment is a still window
    assert take.retargeted.all()                 # evaluated frames all come after 1 s
    others = np.delete(np.arange(52), SMILE)
    np.testing.assert_allclose(take.given[:, others], take.reference[:, others], atol=0.01)
    # the flat top of a smile passes as still: it creeps into the neutral at up_rate (0.05),
    # and the next rest pulls it back down
    creep = take.reference[:, SMILE] - take.given[:, SMILE]
    assert 0.0 <= creep.max() < 0.06 and creep.mean() < 0.02
    assert 'first neutral at 0.90 s' in take.describe() and '0 of 100' in take.describe()


def test_frames_before_the_first_neutral_are_not_retargeted():
    # a smile during the first second: no button, and the tracker waits for the first rest
    rec = conversation()
    late = Recording(rec.times, rec.blendshapes.copy(), rec.source)
    late.blendshapes[:60, SMILE] += np.linspace(0, 0.5, 60)          # moving for 2 s
    with pytest.raises(CalibrationError, match='moved during calibration'):
        calibrated_take(late, AUTO)                # nothing to score against: refused
    # a tracker that needs 1.5 s of stillness: its first neutral comes at 1.4 s, and the
    # evaluated frames before it hold the rest pose
    from face_retarget.live.calibration import NeutralTracker

    take = calibrated_take(rec, AUTO, samples=len(rec.times), tracker=NeutralTracker(window=15))
    assert take.first_neutral == pytest.approx(1.4, abs=0.05)
    missed = ~take.retargeted
    assert missed.any() and (take.times[missed] < take.first_neutral).all()
    assert (take.times[take.retargeted] >= take.first_neutral).all()
    assert not take.given[missed].any()


def test_a_take_with_no_still_moment_says_no_neutral_was_found():
    rng = np.random.default_rng(3)
    times = np.arange(0, 20, 1 / RATE)
    moving = Recording(times, rng.random((times.size, 52)), 'moving.csv')
    with pytest.raises(NoNeutralError, match=r'moving\.csv: no neutral found by automatic calibration'):
        calibrated_take(moving, AUTO)
    with pytest.raises(ValueError, match='calibration must be one of'):
        calibrated_take(conversation(), 'guess')


def test_a_take_neither_calibration_can_use_is_reported_with_both_reasons():
    from face_retarget.evaluation.autocal import calibration_study
    from face_retarget.face.robot import load_robot
    from face_retarget.face.sim import make_virtual_face

    rng = np.random.default_rng(4)
    times = np.arange(0, 3, 1 / 60)
    moving = Recording(times, rng.random((times.size, 52)), '/some/lab/path/capture.gesichter')
    robot = load_robot()
    text, data = calibration_study({}, [moving], make_virtual_face(robot), robot,
                                   np.zeros(52), np.ones(52))
    row, = data['rows']
    assert not row['measured'] and not data['met']
    assert 'the button refuses this 3.0 s take (face moved' in row['reason']
    assert 'auto: capture.gesichter: no neutral found by automatic calibration' in row['reason']
    assert '| capture.gesichter | | 180 | not measured: the button refuses' in text
    assert 'NOT met' in text and 'not measurable: capture.gesichter' in text
    assert '/some/lab/path' not in text
