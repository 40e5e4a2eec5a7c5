"""The virtual face is hard in the ways real faces are, and deterministic by seed."""

import numpy as np
import pytest

from face_retarget.face import arkit
from face_retarget.face.robot import load_robot, robot_from_yaml
from face_retarget.face.sim import (
    SimParameterError,
    VirtualFace,
    make_virtual_face,
    random_sim_parameters,
    sim_parameters_from_dict,
)

ROBOT = load_robot()


def idx(name):
    return ROBOT.actuator_names.index(name)


def face(seed=0):
    return make_virtual_face(ROBOT, seed=seed)


def at(**commands):
    row = ROBOT.rest.copy()
    for name, value in commands.items():
        row[idx(name)] = value
    return row[None, :]


def test_resting_readout_is_not_zero_and_reads_are_noisy():
    f = face()
    rest = np.repeat(ROBOT.rest[None], 200, axis=0)
    reads = f.observe(rest)
    assert reads.shape == (200, 52)
    assert (reads >= 0).all() and (reads <= 1).all()
    assert reads.mean(axis=0).max() > 0.1          # non-zero default read-out
    blink = reads[:, arkit.blendshape_index('eyeBlinkLeft')]
    assert 0.005 < blink.std() < 0.02              # camera noise about 0.01


def test_dead_actuators_have_no_effect():
    f = face()
    base = f.expected(at())
    for name in ('tongue_out', 'neck_pitch'):
        np.testing.assert_array_equal(f.expected(at(**{name: 255})), base)


def test_some_blendshapes_cannot_be_made():
    f = face()
    commands = ROBOT.sample_commands(np.random.default_rng(0), 3000)
    spread = f.expected(commands).std(axis=0)
    assert spread[arkit.blendshape_index('tongueOut')] == 0
    assert spread[arkit.blendshape_index('cheekPuff')] == 0


def test_dead_zone_has_zero_gradient_near_rest():
    f = face()
    jaw = arkit.blendshape_index('jawOpen')
    small = [f.expected(at(jaw_open=u))[0, jaw] for u in (0, 10, 30, 50)]
    assert np.ptp(small) == 0                      # valve not open yet: nothing moves
    assert f.expected(at(jaw_open=200))[0, jaw] > small[0] + 0.3


def test_responses_saturate():
    f = face()
    smile = arkit.blendshape_index('mouthSmileLeft')
    values = [f.expected(at(lip_corner_pull_l=u))[0, smile] for u in (100, 150, 200, 255)]
    steps = np.diff(values)
    assert (steps > 0).all() and steps[-1] < steps[0]


def test_cross_coupling_both_ways():
    f = face()
    moved = np.abs(f.expected(at(lip_corner_pull_l=255)) - f.expected(at()))[0] > 0.02
    assert moved.sum() >= 3                        # one actuator, several shapes
    squint = arkit.blendshape_index('eyeSquintLeft')
    movers = [n for n in ROBOT.actuator_names
              if abs(f.expected(at(**{n: 255}))[0, squint] - f.expected(at())[0, squint]) > 0.02]
    assert len(movers) >= 3                        # one shape, several actuators


def test_open_jaw_changes_what_the_lips_do():
    f = face()
    smile = arkit.blendshape_index('mouthSmileLeft')
    closed = f.expected(at(lip_corner_pull_l=255))[0, smile] - f.expected(at())[0, smile]
    opened = (f.expected(at(lip_corner_pull_l=255, jaw_open=255))[0, smile]
              - f.expected(at(jaw_open=255))[0, smile])
    assert opened < closed - 0.1


def test_left_right_asymmetry():
    f = face()
    left = f.expected(at(lip_corner_pull_l=200))[0, arkit.blendshape_index('mouthSmileLeft')]
    right = f.expected(at(lip_corner_pull_r=200))[0, arkit.blendshape_index('mouthSmileRight')]
    assert abs(left - right) > 0.02


def test_bidirectional_actuator_around_rest():
    f = face()
    look_in_left = arkit.blendshape_index('eyeLookInLeft')
    look_out_left = arkit.blendshape_index('eyeLookOutLeft')
    right = f.expected(at(eyes_yaw=255))[0]
    left = f.expected(at(eyes_yaw=0))[0]
    assert right[look_in_left] > 0.3 and right[look_out_left] < 0.05
    assert left[look_out_left] > 0.3 and left[look_in_left] < 0.05


def test_deterministic_by_seed():
    commands = ROBOT.sample_commands(np.random.default_rng(3), 20)
    np.testing.assert_array_equal(face(7).observe(commands), face(7).observe(commands))
    assert not np.array_equal(face(7).observe(commands), face(8).observe(commands))


def test_tears_are_counted():
    f = face()
    f.observe(at(upper_lid_open_l=100, upper_lid_close_l=100))
    f.observe(at(upper_lid_open_l=100))
    assert f.tear_count == 1


def test_bad_commands_are_refused():
    f = face()
    with pytest.raises(ValueError, match=r'shape \(N, 32\)'):
        f.observe(np.zeros((1, 5)))
    with pytest.raises(ValueError, match='NaN'):
        f.observe(np.full((1, 32), np.nan))


def test_parameter_file_errors_name_the_field():
    with pytest.raises(SimParameterError, match=r"actuators\.nope: not an actuator"):
        sim_parameters_from_dict({'actuators': {'nope': {}}}, ROBOT, 'p.yaml')
    with pytest.raises(SimParameterError, match="unknown blendshape name 'smile'"):
        sim_parameters_from_dict(
            {'actuators': {'jaw_open': {'effects': {'smile': 1}}}}, ROBOT, 'p.yaml')
    with pytest.raises(SimParameterError, match=r"not 'nikola'"):
        sim_parameters_from_dict({'robot': 'other'}, ROBOT, 'p.yaml')


def test_random_face_for_another_robot():
    other = robot_from_yaml("""
name: other
actuators:
  - {name: m0, min: 0, max: 100, rest: 0}
  - {name: m1, min: 0, max: 100, rest: 50}
  - {name: m2, min: 0, max: 100, rest: 0}
  - {name: m3, min: 0, max: 100, rest: 0}
antagonistic_pairs: [[m0, m2]]
""")
    params = random_sim_parameters(other, seed=5)
    f = VirtualFace(other, params, seed=1)
    reads = f.observe(other.sample_commands(np.random.default_rng(0), 50))
    assert reads.shape == (50, 52)
    assert not np.array_equal(params.weights, random_sim_parameters(other, seed=6).weights)
