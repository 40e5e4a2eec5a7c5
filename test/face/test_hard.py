"""face.hard: the 'hard' virtual face has weak, redundant and saturating actuators; the default
face is left as it is."""

from __future__ import annotations

import numpy as np

from face_retarget.face.backend import resolve_face
from face_retarget.face.hard import hard_face, make_hard_face
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import load_sim_parameters, make_virtual_face, sim_parameters_path


def _effect(face, robot, k: int, level: float = 1.0) -> np.ndarray:
    """Noise-free read-out change when actuator k goes from rest toward its max."""
    u = robot.rest.copy()
    u[k] = robot.rest[k] + level * (robot.upper[k] - robot.rest[k])
    return face.expected(u)[0] - face.expected(robot.rest)[0]


def test_the_hard_preset_has_the_mechanisms_it_names():
    robot = load_robot()
    base = load_sim_parameters(sim_parameters_path(robot), robot)
    preset = hard_face(robot, base)
    default, hard = make_virtual_face(robot), make_hard_face(robot)
    index = {n: i for i, n in enumerate(robot.actuator_names)}
    assert len(preset.weak) >= 5 and len(preset.redundant) >= 5
    assert set(preset.invisible) == {'tongue_out', 'neck_pitch'}
    for name in preset.weak:        # barely visible: a few camera-noise widths at full command
        k = index[name]
        assert np.abs(_effect(hard, robot, k)).max() < 0.15
        assert np.abs(_effect(default, robot, k)).max() > 0.3
    for twin, partner in preset.redundant:   # both move the same shapes
        a, b = _effect(hard, robot, index[twin]), _effect(hard, robot, index[partner])
        assert np.corrcoef(a, b)[0, 1] > 0.9
        assert (robot.actuator_names.index(twin), index[partner]) not in robot.antagonistic_pairs
    # saturation: half a command already gives most of the full effect
    strong = [k for k in range(robot.num_actuators)
              if robot.actuator_names[k] not in preset.weak and base.weights[k].any()]
    ratio_hard = [np.abs(_effect(hard, robot, k, 0.5)).sum() / np.abs(_effect(hard, robot, k)).sum()
                  for k in strong]
    ratio_default = [np.abs(_effect(default, robot, k, 0.5)).sum()
                     / np.abs(_effect(default, robot, k)).sum() for k in strong]
    assert np.median(ratio_hard) > np.median(ratio_default) + 0.1
    assert 'weak actuators' in preset.describe() and 'redundant pairs' in preset.describe()


def test_sim_hard_is_a_face_spec_and_the_default_face_is_unchanged():
    robot = load_robot()
    commands = robot.sample_commands(np.random.default_rng(0), 50)
    hard = resolve_face('sim-hard', robot, seed=3)
    np.testing.assert_allclose(hard.expected(commands), make_hard_face(robot, seed=3).expected(commands))
    default = resolve_face('sim', robot, seed=3)
    params = load_sim_parameters(sim_parameters_path(robot), robot)
    np.testing.assert_array_equal(default.params.weights, params.weights)
    np.testing.assert_array_equal(default.params.curvature, params.curvature)
    assert not np.allclose(hard.expected(commands), default.expected(commands), atol=0.05)
