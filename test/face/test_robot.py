"""Robot description: validation messages, normalisation, skin constraint, sampling rule."""

import numpy as np
import pytest
import yaml

from face_retarget.face.robot import RobotDescriptionError, load_robot, robot_from_yaml

SMALL = """
name: tiny
actuators:
  - {name: a, min: 0, max: 255, rest: 0}
  - {name: b, min: 10, max: 110, rest: 10}
  - {name: c, min: -50, max: 50, rest: 0}
antagonistic_pairs:
  - [a, b]
blendshapes: [jawOpen, mouthSmileLeft]
settle_time: 0.5
"""


def small():
    return robot_from_yaml(SMALL, 'tiny.yaml')


def with_change(path, value):
    data = yaml.safe_load(SMALL)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return yaml.safe_dump(data)


def test_reference_robot_loads():
    robot = load_robot()
    assert robot.name == 'nikola'
    assert robot.num_actuators == 32
    assert len(robot.blendshapes) == 52
    assert robot.antagonistic_pairs
    assert robot.settle_time == 1.0


def test_small_robot_fields():
    robot = small()
    assert robot.actuator_names == ('a', 'b', 'c')
    assert robot.blendshapes == ('jawOpen', 'mouthSmileLeft')
    np.testing.assert_array_equal(robot.blendshape_indices, [17, 23])
    assert robot.antagonistic_pairs == ((0, 1),)


@pytest.mark.parametrize('path,value,needle', [
    (('antagonistic_pairs',), [['a', 'zz']], "unknown pair member 'zz'"),
    (('actuators', 1, 'min'), 200, 'min (200) >= max (110)'),
    (('actuators', 0, 'rest'), 300, 'actuators[0] (a).rest: 300 outside [0, 255]'),
    (('actuators', 1, 'name'), 'a', "duplicate actuator name 'a'"),
    (('blendshapes',), ['jawOpen', 'mouthSmile'], "blendshapes[1]: unknown blendshape name 'mouthSmile'"),
    (('actuators', 2, 'max'), 'high', "actuators[2] (c).max: not a number: 'high'"),
    (('settle_time',), -1, 'settle_time'),
    (('name',), '', 'name: missing'),
])
def test_bad_descriptions_name_the_field(path, value, needle):
    with pytest.raises(RobotDescriptionError) as err:
        robot_from_yaml(with_change(path, value), 'bad.yaml')
    assert needle in str(err.value)
    assert str(err.value).startswith('bad.yaml: ')


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(RobotDescriptionError, match='cannot read'):
        load_robot(tmp_path / 'missing.yaml')
    with pytest.raises(RobotDescriptionError, match='not valid YAML'):
        robot_from_yaml('name: [unclosed', 'x.yaml')


def test_normalise_round_trip():
    robot = small()
    rng = np.random.default_rng(0)
    x = rng.uniform(robot.lower, robot.upper, size=(100, 3))
    z = robot.normalise(x)
    assert z.min() >= -1 and z.max() <= 1
    np.testing.assert_allclose(robot.normalise(robot.lower), -1)
    np.testing.assert_allclose(robot.normalise(robot.upper), 1)
    np.testing.assert_allclose(robot.denormalise(z), x)
    # The paper's eq. 1 for 0..255: x / 127.5 - 1.
    nikola = load_robot()
    np.testing.assert_allclose(nikola.normalise(np.full(32, 51.0)), 51 / 127.5 - 1)


def test_skin_constraint_subtracts_smaller_from_larger():
    robot = small()
    out = robot.skin_constraint(np.array([[200, 60, 5], [30, 110, 0], [0, 50, 1], [80, 10, 2]]))
    # a=200 (act 200), b=60 (act 50): a -> 150, b -> min
    np.testing.assert_array_equal(out, [[150, 10, 5], [0, 80, 0], [0, 50, 1], [80, 10, 2]])
    assert not robot.violations(out).any()


def test_violations_flags_ranges_pairs_and_nonfinite():
    robot = small()
    bad = robot.violations(np.array([
        [0, 10, 0],        # fine
        [1, 11, 0],        # pair both active
        [256, 10, 0],      # out of range
        [np.nan, 10, 0],   # not finite
    ]))
    np.testing.assert_array_equal(bad, [False, True, True, True])


def test_make_safe_rounds_clips_and_constrains():
    robot = small()
    out = robot.make_safe(np.array([[300.4, 20.6, -70.2]]))
    np.testing.assert_array_equal(out, [[255 - 11, 10, -50]])


def test_sampling_rule():
    robot = load_robot()
    commands = robot.sample_commands(np.random.default_rng(1), 5000)
    assert commands.shape == (5000, 32)
    assert (commands >= robot.lower).all() and (commands <= robot.upper).all()
    assert np.array_equal(commands, np.rint(commands))
    assert not robot.violations(commands).any()
    membership = np.zeros(32, dtype=int)
    for i, j in robot.antagonistic_pairs:
        membership[[i, j]] += 1
    for k in range(32):
        # Zeroed once per pair it belongs to, each time with probability 1/2.
        zeroed = (commands[:, k] == 0).mean()
        assert zeroed == pytest.approx(1 - 0.5 ** membership[k], abs=0.04)
    free = [k for k in range(32) if all(k not in p for p in robot.antagonistic_pairs)]
    assert commands[:, free].mean() == pytest.approx(127.5, abs=3)


def test_fingerprint_distinguishes_robots():
    assert small().fingerprint() != load_robot().fingerprint()
    assert small().fingerprint() == robot_from_yaml(small().to_yaml()).fingerprint()
