"""Reading timed faces: settled readings, robot time, faults, and collecting from them."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from support.timed_face import TimedOnlyFace

from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.collection import collect
from face_retarget.data.dataset import load_collection_bag
from face_retarget.data.settle import CALIBRATION_SAMPLES, SettleError
from face_retarget.data.timed import SettledFace, TimedSampler
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import VirtualFace, make_virtual_face, random_sim_parameters

ROBOT = load_robot()


def _faces():
    yield 'nikola', make_virtual_face(ROBOT, seed=0)
    params = random_sim_parameters(ROBOT, seed=5)
    yield 'random', VirtualFace(ROBOT, params, seed=0)
    d = params.dynamics
    slow = dataclasses.replace(d, delay=d.delay * 2, time_constant=d.time_constant * 2.5)
    yield 'slow', VirtualFace(ROBOT, dataclasses.replace(params, dynamics=slow), seed=0)


def _motion_to_come(face: VirtualFace) -> np.ndarray:
    """What the noise-free face will still do from now on (its state run far ahead)."""
    later = copy.deepcopy(face._state)
    now = face.expected(face._state.skin[None])[0]
    return np.abs(face.expected(later.advance(later.time + 5.0)[None])[0] - now)


@pytest.mark.parametrize('name,face', list(_faces()), ids=lambda v: v if isinstance(v, str) else '')
def test_auto_never_records_a_face_that_is_still_moving(name, face):
    sampler = TimedSampler(face, ROBOT, 'auto')
    sampler.start()
    sigma = face.params.noise_std
    worst = []
    commands = ROBOT.sample_commands(np.random.default_rng(7), 150)
    for k, _ in enumerate(sampler.readings(commands)):
        if k >= CALIBRATION_SAMPLES:
            worst.append(_motion_to_come(face).max() / sigma)
    sampler.close()
    # The camera's own noise is 1 sigma per frame: what is left to move is below that scale.
    assert max(worst) < 4.0, f'{name}: recorded with {max(worst):.1f} sigma still to move'
    assert np.median(worst) < 1.5
    times = np.array(sampler.stats.settle_times[CALIBRATION_SAMPLES:])
    assert times.max() < ROBOT.settle_time and sampler.stats.capped == 0


def test_fixed_waits_the_settle_time_and_auto_far_less_for_readings_as_good():
    errors, seconds = {}, {}
    commands = ROBOT.sample_commands(np.random.default_rng(8), 80)
    for mode in ('fixed', 'auto'):
        face = make_virtual_face(ROBOT, seed=0)
        sampler = TimedSampler(face, ROBOT, mode)
        sampler.start()
        readings = np.stack(list(sampler.readings(commands)))
        sampler.close()
        errors[mode] = np.abs(readings - face.expected(commands)).sum(axis=1)[CALIBRATION_SAMPLES:].mean()
        seconds[mode] = np.array(sampler.stats.settle_times[CALIBRATION_SAMPLES:])
    assert np.allclose(seconds['fixed'], ROBOT.settle_time, atol=1 / 60)
    assert seconds['auto'].mean() < 0.5 * seconds['fixed'].mean()
    assert errors['auto'] <= 1.05 * errors['fixed']


@pytest.mark.parametrize('name,face', list(_faces()), ids=lambda v: v if isinstance(v, str) else '')
def test_predict_records_sooner_than_auto_with_readings_as_good_as_one_frame(name, face):
    """settle predict extrapolates the approach: sooner, and no further from the settled face
    than a frame at rest is (the noise a fixed wait records)."""
    commands = ROBOT.sample_commands(np.random.default_rng(9), 120)
    errors, seconds = {}, {}
    for mode in ('auto', 'predict'):
        run = copy.deepcopy(face)
        sampler = TimedSampler(run, ROBOT, mode)
        sampler.start()
        rows = []
        for k, reading in enumerate(sampler.readings(commands)):
            if k >= CALIBRATION_SAMPLES:
                later = copy.deepcopy(run._state)
                rows.append(reading - run.expected(later.advance(later.time + 5.0)[None])[0])
        sampler.close()
        errors[mode] = np.stack(rows) / run.params.noise_std
        seconds[mode] = np.mean(sampler.stats.settle_times[CALIBRATION_SAMPLES:])
        if mode == 'predict':
            assert sampler.stats.predict_frames >= 4
            assert sampler.stats.predicted > 0.9 * (len(commands) - CALIBRATION_SAMPLES)
    assert seconds['predict'] < 0.95 * seconds['auto'], name
    assert np.sqrt((errors['predict'] ** 2).mean()) < 1.2, name      # a frame's noise: 1
    assert np.abs(errors['predict']).max() < 8.0, name


@pytest.mark.parametrize('fault,needle', [
    ('backwards', 'clock went backwards'),
    ('stall', 'the camera stalled'),
])
def test_a_broken_clock_stops_the_collection_naming_the_face(tmp_path, fault, needle):
    out = tmp_path / 'bag'
    face = TimedOnlyFace(ROBOT, fault=fault, after=400)
    with pytest.raises(SettleError, match=needle) as info:
        collect(face, ROBOT, out, 200, seed=1, checkpoint_every=5)
    assert "timed_face (a user's face)" in str(info.value)
    before = int(bag_custom_data(out)['samples_committed'])
    data = load_collection_bag(out)
    assert 0 < len(data) == before < 200          # what was read before the fault is kept
    # and nothing read from the broken clock: every reading came before frame 400
    assert face.frames > 400


def test_a_camera_that_never_delivers_is_noticed(tmp_path):
    robot = dataclasses.replace(ROBOT, settle_time=0.05)
    face = TimedOnlyFace(robot, fault='hang', after=100)
    with pytest.raises(SettleError, match=r'stalled: no frame within 1\.1 s'):
        collect(face, robot, tmp_path / 'bag', 200, seed=1, checkpoint_every=5)


def test_a_nan_frame_is_dropped_with_a_warning_and_the_next_one_is_used(tmp_path):
    warnings = []
    face = TimedOnlyFace(ROBOT, fault='nan', after=150)
    result = collect(face, ROBOT, tmp_path / 'bag', 30, seed=1, warn=warnings.append)
    assert result.samples == 30
    assert len(warnings) == 1 and 'NaN' in warnings[0] and 'timed_face' in warnings[0]
    assert np.isfinite(load_collection_bag(tmp_path / 'bag').observed).all()


def test_robot_time_is_kept_across_a_resume(tmp_path):
    out = tmp_path / 'bag'
    first = collect(make_virtual_face(ROBOT, seed=0), ROBOT, out, 40, seed=2, checkpoint_every=20)
    meta = bag_custom_data(out)
    assert meta['settle'] == 'auto'
    assert float(meta['robot_seconds']) == pytest.approx(first.robot_seconds, abs=1e-3)
    second = collect(make_virtual_face(ROBOT, seed=1), ROBOT, out, 70, seed=2, resume=True)
    assert second.new_samples == 30
    assert second.robot_seconds == pytest.approx(first.robot_seconds + second.stats.robot_seconds, abs=1e-3)
    assert float(bag_custom_data(out)['robot_seconds']) == pytest.approx(second.robot_seconds, abs=1e-3)
    with pytest.raises(Exception, match="settle 'auto', not 'fixed'"):
        collect(make_virtual_face(ROBOT, seed=1), ROBOT, out, 80, seed=2, resume=True, settle='fixed')


def test_a_predicted_collection_says_so_and_resumes_as_one(tmp_path):
    out = tmp_path / 'bag'
    collect(make_virtual_face(ROBOT, seed=0), ROBOT, out, 40, seed=2, settle='predict',
            checkpoint_every=20)
    meta = bag_custom_data(out)
    assert meta['settle'] == 'predict' and int(meta['settle_predict_frames']) >= 4
    assert 0 < int(meta['settle_run_predicted']) <= 40 - CALIBRATION_SAMPLES
    second = collect(make_virtual_face(ROBOT, seed=1), ROBOT, out, 60, seed=2, resume=True)
    assert second.settle == 'predict' and second.stats.predicted > 0
    with pytest.raises(Exception, match="settle 'predict', not 'auto'"):
        collect(make_virtual_face(ROBOT, seed=1), ROBOT, out, 80, seed=2, resume=True, settle='auto')


def test_a_face_with_only_observe_cannot_settle_auto(tmp_path):
    class ObserveOnly:
        def observe(self, commands):
            return np.zeros((len(commands), 52))

    with pytest.raises(ValueError, match='--settle auto needs a face with the timed protocol'):
        collect(ObserveOnly(), ROBOT, tmp_path / 'bag', 5, seed=0, settle='auto')


def test_settled_face_gives_a_timed_only_face_observe():
    face = TimedOnlyFace(ROBOT)
    settled = SettledFace(face, ROBOT)
    commands = ROBOT.sample_commands(np.random.default_rng(3), CALIBRATION_SAMPLES + 5)
    readings = settled.observe(commands)
    assert readings.shape == (len(commands), 52)
    truth = face._face.expected(commands)
    assert np.abs(readings - truth).max() < 0.06
    settled.close()


class PausingClock:
    """The virtual face, its clock jumped ahead on request (the collector paused, the robot's
    clock went on)."""

    def __init__(self, face):
        self.face, self.offset, self.camera_rate = face, 0.0, face.camera_rate

    def apply(self, commands):
        return self.face.apply(commands) + self.offset

    def read(self):
        t, frame = self.face.read()
        return t + self.offset, frame


def test_a_pause_between_batches_is_not_a_stall_but_one_inside_a_batch_is():
    face = PausingClock(make_virtual_face(ROBOT, seed=0))
    sampler = TimedSampler(face, ROBOT, 'fixed', settle_time=0.2)
    commands = ROBOT.sample_commands(np.random.default_rng(3), 4)
    assert len(list(sampler.readings(commands[:2]))) == 2
    face.offset += 30.0                # e.g. an active round training between two batches
    assert len(list(sampler.readings(commands[2:]))) == 2
    batch = sampler.readings(commands)
    next(batch)
    face.offset += 30.0
    with pytest.raises(SettleError, match='the camera stalled'):
        next(batch)
    sampler.close()
