"""Live person/robot comparison: measured robot default, largest differences, response time."""

from __future__ import annotations

import numpy as np

from face_retarget.face.arkit import NUM_BLENDSHAPES, blendshape_index
from face_retarget.view.comparison import LiveComparison, best_alignment_lag

JAW = blendshape_index('jawOpen')


def test_best_alignment_lag_finds_a_known_delay() -> None:
    t = np.arange(0.0, 6.0, 1 / 60)
    wave = (np.sin(2 * np.pi * 0.7 * t) > 0).astype(float)[:, None]     # steps, like a person
    delayed = np.interp(t - 0.35, t, wave[:, 0])[:, None]
    found = best_alignment_lag(t, wave, t, delayed, max_lag=1.0)
    assert found is not None
    assert abs(found[0] - 0.35) <= 0.021 and found[1] < 0.02


def test_default_is_measured_at_rest_then_readings_are_calibrated() -> None:
    rest = np.zeros(3)
    live = LiveComparison(robot_rest=rest, settle_time=0.5, rest_frames=4)
    resting = np.full(NUM_BLENDSHAPES, 0.1)
    live.add_applied(np.array([0.0, 50.0, 0.0]), 0.0)       # not at rest: nothing counts
    for k in range(5):
        live.add_observed(resting, 0.1 * k)
    assert not live.snapshot().robot_calibrated
    assert 'pending' in live.snapshot().default_source
    live.add_applied(rest, 1.0)
    for k in range(6):                                      # 1.0..1.5: settling, 1.5..: counted
        live.add_observed(resting, 1.0 + 0.1 * k)
    assert not live.snapshot().robot_calibrated
    for k in range(4):
        live.add_observed(resting, 1.6 + 0.1 * k)
    snap = live.snapshot()
    assert snap.robot_calibrated and 'mean of 4 observed frames' in snap.default_source
    opened = resting.copy()
    opened[JAW] = 0.9
    live.add_observed(opened, 3.0)
    robot = live.snapshot().robot
    assert robot is not None
    assert np.isclose(robot[JAW], 0.8) and np.allclose(np.delete(robot, JAW), 0.0)


def test_differences_largest_first_and_refusals_counted() -> None:
    live = LiveComparison(robot_default=np.zeros(NUM_BLENDSHAPES), default_source='model', top=2)
    person = np.zeros(NUM_BLENDSHAPES)
    person[JAW], person[0] = 0.9, 0.3
    for t in (0.0, 0.1):
        live.add_target(person, t)
        live.add_observed(np.zeros(NUM_BLENDSHAPES), t)
    before = live.snapshot()
    assert [d[0] for d in before.differences] == ['jawOpen', 'eyeBlinkLeft']
    assert before.response is None and 'held still' in before.response_note
    live.refuse('target')
    after = live.snapshot()
    assert after.counts['refused_target'] == 1 and after.version > before.version
    assert after.person is not None and after.person[JAW] == 0.9


def test_response_time_of_a_robot_that_follows_late() -> None:
    live = LiveComparison(robot_default=np.zeros(NUM_BLENDSHAPES), default_source='model',
                          window=4.0, max_lag=1.0)
    for k in range(6 * 60):
        t = k / 60
        person = np.zeros(NUM_BLENDSHAPES)
        person[JAW] = float((t % 2.0) >= 1.0)
        robot = np.zeros(NUM_BLENDSHAPES)
        robot[JAW] = float(((t - 0.25) % 2.0) >= 1.0) if t >= 0.25 else 0.0
        live.add_target(person, t)
        live.add_observed(robot, t)
    response = live.snapshot().response
    assert response is not None and abs(response.lag - 0.25) <= 0.021
