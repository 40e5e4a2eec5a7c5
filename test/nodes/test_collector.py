"""Collection through ROS (collector + nikola_driver + virtual_face), crash and resume; the
committed collection bag trains a surrogate; bag_record / bag_replay round trip."""

from __future__ import annotations

import re
import signal
import subprocess
import time

import numpy as np
import torch
from support import BAGS, VENV_BIN, NodeProcess, assert_clean_exit, node_processes

from face_retarget.data.bagio import bag_custom_data, read_multiarray_topic
from face_retarget.data.collection import COMMANDS_TOPIC, RAW_TOPIC, sample_commands_at
from face_retarget.data.dataset import load_collection_bag, split_indices
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.model import load_model

COLLECTION_BAG = BAGS / 'collection_virtual_nikola_400'
HUMAN_BAG = BAGS / 'human_alex_rom_3_12s'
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
    params = {'out': str(bag), 'samples': 30, 'seed': 5, 'settle_time': 0.5, 'checkpoint_every': 10}
    with node_processes(ros_domain, FACE, tmp_path):
        first = NodeProcess('collector', ros_domain, params, log_dir=tmp_path)
        deadline = time.monotonic() + 60
        while _committed(bag) < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        first.proc.send_signal(signal.SIGKILL)  # a crash: no clean-up at all
        first.proc.wait()
        crashed_at = _committed(bag)
        assert 10 <= crashed_at < 30, first.output()
        second = NodeProcess('collector', ros_domain, params, log_dir=tmp_path)
        second.proc.wait(90)  # exits by itself when the bag is complete
        code, out = second.stop()
        assert_clean_exit('collector', code, out)
        assert f'resuming {bag} at {crashed_at} samples' in out
    data = load_collection_bag(bag)
    assert len(data) == 30 and bag_custom_data(bag)['complete'] == 'true'
    # Exactly the samples an uninterrupted run draws: none repeated, none skipped.
    np.testing.assert_array_equal(data.commands, sample_commands_at(robot, 5, 0, 30))
    assert not robot.violations(data.commands).any()
    # Each reading is the virtual face at that command (camera noise 0.01).
    face = make_virtual_face(robot, seed=0)
    assert np.abs(data.observed - face.expected(data.commands)).max() < 0.06
    assert np.abs(data.robot_default - face.expected(robot.rest[None])[0]).max() < 0.03


def test_committed_collection_bag_trains_a_surrogate(robot, tmp_path):
    """The bag recorded through collector + virtual_face trains with `face-retarget train`."""
    data = load_collection_bag(COLLECTION_BAG)
    assert len(data) >= 300 and data.robot.fingerprint() == robot.fingerprint()
    assert bag_custom_data(COLLECTION_BAG)['face'] == 'ros'
    assert not robot.violations(data.commands).any()
    out = tmp_path / 'model.pt'
    proc = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'train', str(COLLECTION_BAG), '--out', str(out),
         '--grid', 'tiny', '--inverse-grid', 'none', '--max-epochs', '60', '--quiet'],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    bundle = load_model(out, robot=robot)
    assert bundle.metadata['training']['sources'] == [str(COLLECTION_BAG.resolve())]
    # Better than predicting the training mean on the held-out validation split.
    train, val, _ = split_indices(len(data), seed=0)
    x = torch.as_tensor(robot.normalise(data.commands[val]), dtype=torch.float32)
    with torch.no_grad():
        model_mae = float(np.abs(bundle.surrogate(x).numpy() - data.targets[val]).mean())
    mean_mae = float(np.abs(data.targets[train].mean(axis=0) - data.targets[val]).mean())
    assert model_mae < 0.6 * mean_mae, (model_mae, mean_mae)


def test_bag_replay_and_record_round_trip(ros_domain, tmp_path):
    out = tmp_path / 'recorded'
    with node_processes(ros_domain, [
        ('bag_record', {'topics': [RAW_TOPIC, COMMANDS_TOPIC], 'out': str(out),
                        'checkpoint_period': 0.5}),
    ], tmp_path) as procs:
        procs['bag_record'].wait_for_output('recording [')
        replay = NodeProcess('bag_replay', ros_domain,
                             {'bag': str(HUMAN_BAG), 'rate': 6.0, 'topics': [RAW_TOPIC],
                              'wait_for_subscribers': 20.0}, log_dir=tmp_path)
        replay.proc.wait(60)
        code, replay_out = replay.stop()
        assert_clean_exit('bag_replay', code, replay_out)
        assert 'replayed 361 messages' in replay_out
        time.sleep(1.0)
    stamps_in, frames_in = read_multiarray_topic(HUMAN_BAG, RAW_TOPIC)
    stamps_out, frames_out = read_multiarray_topic(out, RAW_TOPIC)
    # Reliable on both ends: every message, in order, byte for byte the same values.
    np.testing.assert_array_equal(frames_out, frames_in)
    # Recorded at 6x speed: the recording spans about 1/6 of the original.
    span_in = (stamps_in[-1] - stamps_in[0]) / 1e9
    span_out = (stamps_out[-1] - stamps_out[0]) / 1e9
    assert span_in / 6 * 0.7 < span_out < span_in / 6 * 2.0, (span_in, span_out)


def test_cli_collect_with_the_ros_face(ros_domain, robot, tmp_path):
    """`face-retarget collect --face ros`: the CLI's collection loop, the face on the graph."""
    from support import REPO, VENV_BIN, ros_env

    fast = tmp_path / 'nikola_fast.yaml'  # Nikola with a shorter settle time, same fingerprint
    fast.write_text(re.sub(r'^settle_time: [0-9.]+', 'settle_time: 0.5',
                           (REPO / 'config' / 'nikola.yaml').read_text(), flags=re.M))
    (tmp_path / 'nikola_fast_sim.yaml').write_text((REPO / 'config' / 'nikola_sim.yaml').read_text())
    assert 'settle_time: 0.5' in fast.read_text()
    face = [(exe, params | {'robot': str(fast)}) for exe, params in FACE]
    out = tmp_path / 'cli_bag'
    with node_processes(ros_domain, face, tmp_path):
        result = subprocess.run(
            [str(VENV_BIN / 'face-retarget'), 'collect', '--face', 'ros', '--robot', str(fast),
             '--samples', '12', '--seed', '2', '--out', str(out), '--quiet'],
            capture_output=True, text=True, env=ros_env(ros_domain), timeout=120)
    assert result.returncode == 0, result.stderr
    data = load_collection_bag(out)
    np.testing.assert_array_equal(data.commands, sample_commands_at(robot, 2, 0, 12))
    expected = make_virtual_face(robot, seed=0).expected(data.commands)
    assert np.abs(data.observed - expected).max() < 0.06


def test_cli_collect_ros_face_without_a_graph_fails_in_one_line(ros_domain, tmp_path):
    from support import VENV_BIN, ros_env

    result = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'collect', '--face', 'ros', '--samples', '2',
         '--out', str(tmp_path / 'bag'), '--quiet'],
        capture_output=True, text=True, env=ros_env(ros_domain, FACE_RETARGET_DISCOVERY_TIMEOUT='1'),
        timeout=60)
    assert result.returncode == 2, result.stderr
    assert 'face-retarget collect: error: --face ros: no driver on commands/direct' in result.stderr
    assert 'Traceback' not in result.stderr
