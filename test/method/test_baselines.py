"""Every baseline returns valid commands (integers, in range, skin constraint) and does its job."""

import numpy as np
import pytest
import torch

from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.baselines import (
    InverseNetworkBaseline,
    LinearRegressionBaseline,
    NearestNeighbourBaseline,
    RandomBaseline,
)
from face_retarget.method.model import SurrogateMLP


@pytest.fixture(scope='module')
def train():
    robot = load_robot()
    face = make_virtual_face(robot, seed=0)
    commands = robot.sample_commands(np.random.default_rng(2), 500)
    targets = np.clip(face.observe(commands) - face.params.default_readout, 0, 1)
    return robot, commands, targets


def baselines(robot, commands, targets):
    torch.manual_seed(0)
    return {
        'random': RandomBaseline(robot, seed=0),
        'nearest_neighbour': NearestNeighbourBaseline(robot, commands, targets),
        'linear_regression': LinearRegressionBaseline(robot, commands, targets),
        'inverse_nn': InverseNetworkBaseline(robot, SurrogateMLP(52, robot.num_actuators, 16, 1)),
    }


def test_every_baseline_returns_safe_commands(train):
    robot, commands, targets = train
    rng = np.random.default_rng(3)
    queries = np.vstack([rng.random((40, 52)), np.zeros((1, 52)), np.ones((1, 52))])
    for name, method in baselines(robot, commands, targets).items():
        out = method(queries)
        assert out.shape == (42, robot.num_actuators), name
        np.testing.assert_array_equal(out, np.rint(out), err_msg=name)
        assert not robot.violations(out).any(), name
        assert (out >= robot.lower).all() and (out <= robot.upper).all(), name


def test_nearest_neighbour_returns_the_training_commands_of_a_training_target(train):
    robot, commands, targets = train
    nn = NearestNeighbourBaseline(robot, commands, targets)
    np.testing.assert_array_equal(nn(targets[[4, 17]]), robot.make_safe(commands[[4, 17]]))


def test_linear_regression_fits_a_linear_relation_exactly():
    robot = load_robot()
    rng = np.random.default_rng(4)
    y = rng.random((300, 52))
    a = rng.normal(0, 0.3, (52, robot.num_actuators))
    x_norm = y @ a * 0.01 + 0.1     # an exactly linear map that stays inside [-1, 1]
    assert np.abs(x_norm).max() < 1
    commands = robot.denormalise(x_norm)
    lr = LinearRegressionBaseline(robot, commands, y)
    np.testing.assert_allclose(np.hstack([y[:5], np.ones((5, 1))]) @ lr.coef, x_norm[:5], atol=1e-8)


def test_random_baseline_follows_the_sampling_rule_and_its_seed(train):
    robot, _commands, _targets = train
    a = RandomBaseline(robot, seed=9)(np.zeros((50, 52)))
    b = RandomBaseline(robot, seed=9)(np.zeros((50, 52)))
    np.testing.assert_array_equal(a, b)
    for i, j in robot.antagonistic_pairs:
        assert ((a[:, i] == robot.lower[i]) | (a[:, j] == robot.lower[j])).all()


def test_inverse_network_of_the_wrong_shape_is_refused(train):
    robot, _, _ = train
    with pytest.raises(ValueError, match='need 52 ->'):
        InverseNetworkBaseline(robot, SurrogateMLP(52, 5, 8, 1))
    with pytest.raises(ValueError, match='non-empty'):
        NearestNeighbourBaseline(robot, np.zeros((0, robot.num_actuators)), np.zeros((0, 52)))
