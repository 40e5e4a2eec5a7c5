"""The face's dynamics: exact lag, delay, rate limit and skin play, and the timed protocol."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from face_retarget.face.dynamics import (
    ActuatorState,
    DynamicsError,
    FaceDynamics,
    dynamics_from_dict,
)
from face_retarget.face.robot import robot_from_dict
from face_retarget.face.sim import SimParameterError, load_sim_parameters, make_virtual_face

ROBOT = robot_from_dict({
    'name': 'two', 'actuators': [{'name': 'a', 'min': 0, 'max': 100}, {'name': 'b', 'min': 0, 'max': 100}],
})


def dynamics(**kw) -> FaceDynamics:
    base = dict(delay=np.array([0.01, 0.03]), time_constant=np.array([0.02, 0.05]),
                rate_limit=np.array([np.inf, np.inf]), hysteresis=np.zeros(2))
    base.update({k: np.asarray(v, dtype=float) for k, v in kw.items()})
    return FaceDynamics(**base)


def test_first_order_lag_after_the_delay_is_exact_whatever_the_step():
    state = ActuatorState(dynamics(), ROBOT, start=np.zeros(2))
    state.send(0.0, np.array([100.0, 50.0]))
    fine = copy.deepcopy(state)
    for t in np.linspace(0.0, 0.2, 401)[1:]:
        fine.advance(float(t))
    coarse = state.advance(0.2)
    np.testing.assert_allclose(coarse, fine.skin, rtol=1e-12, atol=1e-9)
    expected = np.array([100 * (1 - np.exp(-(0.2 - 0.01) / 0.02)), 50 * (1 - np.exp(-(0.2 - 0.03) / 0.05))])
    np.testing.assert_allclose(coarse, expected, rtol=1e-12)


def test_nothing_moves_before_the_transport_delay():
    state = ActuatorState(dynamics(), ROBOT, start=np.zeros(2))
    state.send(0.0, np.array([100.0, 100.0]))
    p = state.advance(0.0099)
    assert p[0] == 0.0 and p[1] == 0.0
    p = state.advance(0.02)
    assert p[0] > 0.0 and p[1] == 0.0     # b waits 30 ms


def test_rate_limit_bounds_the_speed_then_the_lag_takes_over():
    d = dynamics(rate_limit=[2.0, np.inf])          # a: two full ranges per second
    state = ActuatorState(d, ROBOT, start=np.zeros(2))
    state.send(0.0, np.array([100.0, 0.0]))
    times = np.linspace(0.01, 0.6, 240)
    positions = np.array([state.advance(float(t))[0] for t in times])
    speed = np.diff(positions) / np.diff(times)
    assert speed.max() <= 200.0 * (1 + 1e-9)       # 2 ranges/s of a 100-unit range
    assert np.isclose(speed[:20], 200.0).all()      # a straight line at first
    assert positions[-1] > 99.0                      # and it gets there


def test_skin_play_makes_the_approach_direction_shift_the_reading():
    d = dynamics(hysteresis=[0.04, 0.0])             # 4% of the range of play on a
    from_below = ActuatorState(d, ROBOT, start=np.zeros(2))
    from_below.send(0.0, np.array([50.0, 50.0]))
    from_above = ActuatorState(d, ROBOT, start=np.full(2, 100.0))
    from_above.send(0.0, np.array([50.0, 50.0]))
    low, high = from_below.advance(2.0), from_above.advance(2.0)
    assert high[0] - low[0] == pytest.approx(4.0, abs=1e-6)
    assert high[1] == pytest.approx(low[1], abs=1e-9)


def test_time_and_commands_must_go_forward():
    state = ActuatorState(dynamics(), ROBOT)
    state.advance(1.0)
    with pytest.raises(ValueError, match='backwards'):
        state.advance(0.5)
    state.send(2.0, np.zeros(2))
    with pytest.raises(ValueError, match='out of order'):
        state.send(1.5, np.zeros(2))


@pytest.mark.parametrize('block,needle', [
    ({'default': {'time_constant': -1}}, 'dynamics.default.time_constant'),
    ({'actuators': {'c': {'delay': 0.1}}}, 'dynamics.actuators.c: not an actuator'),
    ({'actuators': {'a': {'lag': 0.1}}}, "unknown keys ['lag']"),
    ({'camera_rate': 0}, 'dynamics.camera_rate'),
    ({'camera_delay_frames': 1.5}, 'dynamics.camera_delay_frames'),
    ({'default': {'rate_limit': 0}}, 'rate_limit: must be positive'),
    ({'default': {'hysteresis': 0.7}}, 'hysteresis: must be below 0.5'),
])
def test_bad_dynamics_are_refused_naming_the_field(block, needle):
    with pytest.raises(DynamicsError, match=None) as info:
        dynamics_from_dict(block, ROBOT, 'two_sim.yaml')
    assert needle in str(info.value) and 'two_sim.yaml' in str(info.value)


def test_sim_yaml_errors_in_dynamics_name_the_file(tmp_path, robot):
    path = tmp_path / 'bad_sim.yaml'
    path.write_text('dynamics: {default: {delay: -0.01}}\n')
    with pytest.raises(SimParameterError, match=r'bad_sim\.yaml: dynamics\.default\.delay'):
        load_sim_parameters(path, robot)


def test_timed_virtual_face_settles_on_its_observe_reading(robot):
    face = make_virtual_face(robot, seed=0)
    assert face.camera_rate == 60.0
    command = robot.sample_commands(np.random.default_rng(4), 1)[0]
    t0 = face.clock
    face.apply(command)
    times, frames = zip(*[face.read() for _ in range(90)])
    assert np.allclose(np.diff(times), 1 / 60)        # one frame per read, on its own clock
    assert times[0] == pytest.approx(t0 + 1 / 60)
    settled = face.expected(command[None])[0]
    first, last = np.abs(frames[0] - settled).max(), np.abs(np.mean(frames[-10:], axis=0) - settled).max()
    assert first > 0.1                                  # it had to move there
    assert last < 0.02                                  # and it got there (noise and skin play)


def test_camera_shows_the_face_one_frame_late(robot):
    face = make_virtual_face(robot, seed=0)
    twin = copy.deepcopy(face)
    command = robot.upper.copy()
    command[[p[1] for p in robot.antagonistic_pairs]] = robot.lower[[p[1] for p in robot.antagonistic_pairs]]
    face.apply(command)
    twin.apply(command)
    t, frame = face.read()
    twin.params = dataclasses.replace(twin.params, noise_std=0.0)
    face_now = twin.capture(t - 1 / 60)        # what the face looked like a frame earlier
    assert np.abs(frame - face_now).max() < 0.05
