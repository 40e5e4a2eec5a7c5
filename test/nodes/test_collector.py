"""The `collector` node through ROS (with nikola_driver + virtual_face): crash and resume."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest
from support import NodeProcess, assert_clean_exit, node_processes, wait_until
from support.face_graph import wait_face_follows
from support.takes import write_take

from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.collection import sample_commands_at
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.sim import make_virtual_face

pytestmark = [pytest.mark.process, pytest.mark.graph]

# The face without dynamics: these tests are about the collection's plumbing and resuming,
# not about settling (test/data/test_timed.py); every frame shows the settled face.
FACE = [('nikola_driver', {'control_rate': 100.0, 'watchdog_timeout': 5.0}),
        ('virtual_face', {'camera_rate': 100.0, 'dynamics': False})]


def _committed(bag) -> int:
    try:
        return int(bag_custom_data(bag).get('samples_committed', 0))
    except Exception:
        return 0


def test_collector_resumes_after_a_crash(ros_domain, robot, tmp_path):
    bag = tmp_path / 'collection'
    # settle_time: the cap of auto settling, and half the stall limit: frames may come late
    # from a face on 2 busy cores.
    # settle predict: the mode is the bag's, kept across the crash (on this face without
    # dynamics nothing decays, so it settles as auto does: data.settle.prediction_frames)
    params = {'out': str(bag), 'samples': 30, 'seed': 5, 'settle_time': 0.5, 'checkpoint_every': 10,
              'settle': 'predict'}
    with node_processes(ros_domain, FACE, tmp_path):
        wait_face_follows(ros_domain, robot)
        first = NodeProcess('collector', ros_domain, params, log_dir=tmp_path)
        wait_until(lambda: _committed(bag) >= 10, 60)
        first.proc.send_signal(signal.SIGKILL)  # a crash: no clean-up at all
        first.proc.wait()
        crashed_at = _committed(bag)
        assert 10 <= crashed_at < 30, first.output()
        second = NodeProcess('collector', ros_domain, params, log_dir=tmp_path)
        code, out = second.wait(90)  # exits by itself when the bag is complete
        assert_clean_exit('collector', code, out)
        assert f'resuming {bag} at {crashed_at} samples' in out
    data = load_collection_bag(bag)
    assert len(data) == 30 and bag_custom_data(bag)['complete'] == 'true'
    assert bag_custom_data(bag)['settle'] == 'predict'
    # Exactly the samples an uninterrupted run draws: none repeated, none skipped.
    np.testing.assert_array_equal(data.commands, sample_commands_at(robot, 5, 0, 30))
    assert not robot.violations(data.commands).any()
    # Each reading is the virtual face at that command (camera noise 0.01).
    face = make_virtual_face(robot, seed=0)
    assert np.abs(data.observed - face.expected(data.commands)).max() < 0.06
    assert np.abs(data.robot_default - face.expected(robot.rest[None])[0]).max() < 0.03
pytestmark = [pytest.mark.process, pytest.mark.graph]

# The face without dynamics: these tests are about the collection's plumbing and resuming,
# not about settling (test/data/test_timed.py); every frame shows the settled face.


def test_collector_runs_the_active_strategy(ros_domain, robot, tmp_path):
    """strategy: active through the graph: a random first round, then a trained round, its
    composition and training time in the bag; every command safe."""
    take = write_take(tmp_path / 'take.csv')
    bag = tmp_path / 'active'
    params = {'out': str(bag), 'samples': 45, 'seed': 5, 'settle_time': 0.5,
              'checkpoint_every': 15, 'strategy': 'active', 'prior': str(take),
              'first_round': 30, 'round_size': 15, 'round_epochs': 3, 'round_threads': 1}
    with node_processes(ros_domain, FACE, tmp_path):
        wait_face_follows(ros_domain, robot)
        code, out = NodeProcess('collector', ros_domain, params, log_dir=tmp_path).wait(120)
        assert_clean_exit('collector', code, out)
    assert 'active round 1: trained on 30 samples' in out
    data = load_collection_bag(bag)
    assert len(data) == 45 and not robot.violations(data.commands).any()
    np.testing.assert_array_equal(data.commands[:30], sample_commands_at(robot, 5, 0, 30))
    meta = bag_custom_data(bag)
    assert meta['strategy'] == 'active' and meta['strategy_prior'].startswith('take.csv')
    (only,) = json.loads(meta['strategy_rounds'])
    assert only['start'] == 30 and only['prior'] == 6 and only['train_seconds'] >= 0


@pytest.mark.parametrize('params,needle', [
    ({'strategy': 'banana'}, "strategy 'banana' is not one of random, active"),
    ({'strategy': 'active', 'samples': 20, 'first_round': 30}, '--samples 20 is smaller than one round'),
])
def test_collector_refuses_a_bad_strategy_at_start(ros_domain, tmp_path, params, needle):
    proc = NodeProcess('collector', ros_domain, {'out': str(tmp_path / 'bag'), **params},
                       log_dir=tmp_path)
    code, out = proc.wait(60)
    assert code != 0 and needle in out, out
    assert not (tmp_path / 'bag').exists()
