"""evaluation.live_path: the live path simulated without ROS delays the face by what it models."""

from dataclasses import replace

import numpy as np
import pytest

from face_retarget.evaluation.live_path import PathTiming, simulate_live_path
from face_retarget.evaluation.motion import motion_to_mimic
from face_retarget.face.dynamics import instant_dynamics
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import VirtualFace, make_virtual_face
from face_retarget.live.smoothing import DriverSettings

RATE = 60.0


def _quiet_instant_face(robot):
    """The default face with no camera noise, settling at once, its camera not late."""
    params = make_virtual_face(robot).params
    dynamics = replace(instant_dynamics(robot), camera_delay=0)
    return VirtualFace(robot, replace(params, noise_std=0.0, dynamics=dynamics))


def _step(robot):
    """Rest for 1 s, then one safe pose for 1 s, one command per phone frame."""
    pose = robot.rest.copy()
    pose[:4] = robot.rest[:4] + 0.6 * (robot.upper[:4] - robot.rest[:4])
    send = np.arange(0.0, 2.0, 1 / RATE)
    return send, np.where((send < 1.0)[:, None], robot.rest, pose), pose


def test_the_simulated_face_settles_on_the_command_and_lags_by_the_latency():
    robot = load_robot()
    send, commands, pose = _step(robot)
    settings = DriverSettings(lead=0.0)
    times = {}
    for latency in (0.0, 0.05):
        face = _quiet_instant_face(robot)
        timing = PathTiming(latency=latency, latency_jitter=0.0, tick_jitter=0.0)
        at, frames = simulate_live_path(send, commands, face, settings, timing)
        before, after = face.observe(np.stack([robot.rest, pose]))
        # at rest before the step and on the pose at the end: nothing is lost on the way
        np.testing.assert_allclose(frames[(at > 0.5) & (at < 1.0)], before[None].repeat(
            int(((at > 0.5) & (at < 1.0)).sum()), 0), atol=1e-9)
        np.testing.assert_allclose(frames[-1], after, atol=1e-6)
        times[latency] = motion_to_mimic(at, frames, 1.0, before, after)
    # the driver's filter alone (90% in 2.3 tau, a tick and a frame of rounding), then the
    # latency on top of it
    assert times[0.0] is not None and times[0.05] is not None
    assert 2.3 * settings.time_constant - 1e-9 <= times[0.0] <= 2.3 * settings.time_constant + 2 / RATE
    assert times[0.05] - times[0.0] == pytest.approx(0.05, abs=1 / RATE + 1 / settings.control_rate)


def test_the_moving_face_is_slower_than_an_instant_one_and_runs_are_seeded():
    robot = load_robot()
    send, commands, pose = _step(robot)
    instant = _quiet_instant_face(robot)
    moving = make_virtual_face(robot)
    got = {}
    for name, face in (('instant', instant), ('moving', moving)):
        at, frames = simulate_live_path(send, commands, face, seed=1)
        before, after = face.observe(np.stack([robot.rest, pose]))
        got[name] = motion_to_mimic(at, frames, 1.0, before, after)
    assert got['instant'] < got['moving']
    a = simulate_live_path(send, commands, make_virtual_face(robot), seed=2)
    b = simulate_live_path(send, commands, make_virtual_face(robot), seed=2)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_bad_input_is_refused_with_a_reason():
    robot = load_robot()
    send, commands, _ = _step(robot)
    face = make_virtual_face(robot)
    with pytest.raises(ValueError, match='120 send times for 119 commands'):
        simulate_live_path(send, commands[:-1], face)
    with pytest.raises(ValueError, match='must not go backwards'):
        simulate_live_path(send[::-1], commands, face)
    with pytest.raises(ValueError, match='must be >= 0'):
        PathTiming(latency=-0.01)
    with pytest.raises(ValueError, match='median <= p99'):
        PathTiming.from_latency(0.02, 0.01)


def test_a_measured_latency_is_a_constant_plus_an_exponential_with_its_quantiles():
    timing = PathTiming.from_latency(0.008, 0.020)
    draws = timing.latency + np.random.default_rng(0).exponential(timing.latency_jitter, 200_000)
    assert np.percentile(draws, 50) == pytest.approx(0.008, rel=0.01)
    assert np.percentile(draws, 99) == pytest.approx(0.020, rel=0.02)
    assert PathTiming.from_latency(0.005, 0.005) == PathTiming(0.005, 0.0)
