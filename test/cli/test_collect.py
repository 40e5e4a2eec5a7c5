"""`face-retarget collect / import-csv / bag-info` as a user runs them: real processes; and
`collect --face ros` with the face on a real graph."""

import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from support import REPO, SUPPORT, VENV_BIN, node_processes, ros_env, wait_until
from support.face_graph import wait_face_follows
from support.takes import write_take

from face_retarget.data.bagio import bag_custom_data, bag_topics
from face_retarget.data.collection import RAW_TOPIC, sample_commands_at
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face

pytestmark = pytest.mark.process

TOOL = [sys.executable, '-m', 'face_retarget.cli']
# The face on the graph for --face ros.
# The face without dynamics: the CLI's plumbing, not settling (test/data/test_timed.py).
ROS_FACE = [('nikola_driver', {'control_rate': 100.0, 'watchdog_timeout': 5.0}),
            ('virtual_face', {'camera_rate': 100.0, 'dynamics': False})]


def run(*args, env=None, check=True):
    full_env = dict(os.environ, PYTHONPATH=str(SUPPORT), **(env or {}))
    proc = subprocess.run([*TOOL, *map(str, args)], capture_output=True, text=True,
                          env=full_env, timeout=120)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_collect_with_the_virtual_face(tmp_path):
    out = tmp_path / 'c'
    proc = run('collect', '--samples', 300, '--seed', 5, '--out', out, '--quiet')
    assert '300 samples' in proc.stdout
    assert 'breaking the skin rule or a range: 0' in proc.stdout
    assert bag_topics(out)['commands/applied'] == 300
    proc = run('bag-info', out)
    assert 'Topic:             blendshapes/observed | Count: 300' in proc.stdout
    assert 'version 9' in proc.stdout


def test_collect_with_a_users_face_and_robot(tmp_path):
    robot_file = tmp_path / 'r.yaml'
    robot_file.write_text(
        'name: three\nactuators:\n'
        '  - {name: a, min: 0, max: 10, rest: 0}\n'
        '  - {name: b, min: 0, max: 10, rest: 0}\n'
        '  - {name: c, min: 0, max: 10, rest: 5}\n'
        'antagonistic_pairs: [[a, b]]\n')
    out = tmp_path / 'c'
    run('collect', '--face', 'external_face:make_face', '--robot', robot_file,
        '--samples', 50, '--out', out, '--quiet')
    data = load_collection_bag(out)
    assert data.commands.shape == (50, 3) and data.robot.name == 'three'
    assert bag_custom_data(out)['face'] == 'external_face:make_face'


@pytest.mark.parametrize('face,needle', [
    ('nosuchmodule:make', "cannot import 'nosuchmodule'"),
    ('external_face:missing', "has no 'missing'"),
    ('external_face:NOT_CALLABLE', 'is not callable'),
    ('external_face:no_observe', 'without observe()'),
    ('banana', "expected one of 'ros', 'sim', 'sim-hard' or MODULE:ATTR"),
])
def test_bad_face_is_one_line_error(tmp_path, face, needle):
    out = tmp_path / 'c'
    proc = run('collect', '--face', face, '--samples', 5, '--out', out, check=False)
    assert proc.returncode == 2
    assert needle in proc.stderr and 'Traceback' not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_robot_file_and_existing_output(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\nactuators:\n  - {name: a, min: 5, max: 5}\n')
    proc = run('collect', '--robot', bad, '--samples', 5, '--out', tmp_path / 'c', check=False)
    assert proc.returncode == 2 and 'min (5) >= max (5)' in proc.stderr
    out = tmp_path / 'c2'
    run('collect', '--samples', 5, '--out', out, '--quiet')
    proc = run('collect', '--samples', 5, '--out', out, check=False)
    assert proc.returncode == 2 and 'already exists; pass --resume' in proc.stderr


def test_collect_with_a_users_timed_face(tmp_path):
    """A face with only the timed protocol, from PYTHONPATH: collected with settle detection,
    robot time and settle times printed and kept in the bag."""
    out = tmp_path / 'timed'
    proc = run('collect', '--face', 'timed_face:make_face', '--samples', 40, '--seed', 4,
               '--out', out, '--quiet')
    assert 'settle auto' in proc.stdout and 'robot time' in proc.stdout, proc.stdout
    meta = bag_custom_data(out)
    assert meta['face'] == 'timed_face:make_face' and meta['settle'] == 'auto'
    assert float(meta['robot_seconds']) > 0
    data = load_collection_bag(out)
    np.testing.assert_array_equal(data.commands, sample_commands_at(load_robot(), 4, 0, 40))
    truth = make_virtual_face(load_robot(), seed=3).expected(data.commands)
    assert np.abs(data.observed - truth).max() < 0.06
    # the same commands read as soon as the approach can be extrapolated
    predicted = tmp_path / 'predicted'
    proc = run('collect', '--face', 'timed_face:make_face', '--samples', 40, '--seed', 4,
               '--out', predicted, '--settle', 'predict', '--quiet')
    assert 'settle predict' in proc.stdout and 'predicted from the approach' in proc.stdout
    meta_predicted = bag_custom_data(predicted)
    assert meta_predicted['settle'] == 'predict' and int(meta_predicted['settle_run_predicted']) > 0
    assert float(meta_predicted['robot_seconds']) < float(meta['robot_seconds'])
    again = load_collection_bag(predicted)
    np.testing.assert_array_equal(again.commands, data.commands)
    assert np.abs(again.observed - truth).max() < 0.1


def test_sigkill_mid_timed_collection_then_resume(tmp_path):
    """Killing a timed collection mid-sample loses nothing that was recorded; the resumed
    bag is exactly an uninterrupted draw and keeps the robot time of both runs."""
    out = tmp_path / 'c'
    args = [*TOOL, 'collect', '--face', 'timed_face:make_face', '--samples', '120',
            '--seed', '6', '--checkpoint-every', '10', '--out', str(out), '--quiet']
    env = dict(os.environ, PYTHONPATH=str(SUPPORT), TIMED_FACE_READ_DELAY='0.002')
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert wait_until(lambda: (out / 'metadata.yaml').exists() and int(
        bag_custom_data(out).get('samples_committed', 0)) >= 30, 90), 'no checkpoint of 30'
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = bag_custom_data(out)
    committed = int(first['samples_committed'])
    assert 30 <= committed < 120 and load_collection_bag(out).commands.shape[0] == committed
    run('collect', '--samples', 120, '--seed', 6, '--out', out, '--resume', '--quiet',
        '--face', 'timed_face:make_face')
    data = load_collection_bag(out)
    np.testing.assert_array_equal(data.commands, sample_commands_at(load_robot(), 6, 0, 120))
    final = bag_custom_data(out)
    assert final['complete'] == 'true'
    assert float(final['robot_seconds']) > float(first['robot_seconds']) > 0


def test_sigkill_mid_collection_then_resume(tmp_path):
    out = tmp_path / 'c'
    args = [*TOOL, 'collect', '--face', 'external_face:make_face', '--samples', '400',
            '--seed', '3', '--checkpoint-every', '20', '--out', str(out), '--quiet']
    env = dict(os.environ, PYTHONPATH=str(SUPPORT), EXTERNAL_FACE_DELAY='0.004')
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert wait_until(lambda: (out / 'metadata.yaml').exists() and int(
        bag_custom_data(out).get('samples_committed', 0)) >= 100, 60), 'no checkpoint of 100'
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    committed = int(bag_custom_data(out)['samples_committed'])
    assert 100 <= committed < 400
    assert load_collection_bag(out).commands.shape[0] == committed
    run('collect', '--samples', 400, '--seed', 3, '--out', out, '--resume', '--quiet',
        '--face', 'external_face:make_face')
    data = load_collection_bag(out)
    np.testing.assert_array_equal(data.commands, sample_commands_at(load_robot(), 3, 0, 400))
    assert bag_custom_data(out)['complete'] == 'true'


@pytest.mark.data
def test_import_csv(tmp_path, shared):
    out = tmp_path / 'human'
    proc = run('import-csv', shared / 'data/human-arkit/alex_rom_4.csv', '--out', out,
               '--duration', 5)
    assert RAW_TOPIC in proc.stdout
    count = bag_topics(out)[RAW_TOPIC]
    assert 140 <= count <= 160     # 5 s of rows every 1/30 s
    again = run('import-csv', shared / 'data/human-arkit/alex_rom_4.csv', '--out', out,
                check=False)
    assert again.returncode == 2 and 'already exists' in again.stderr


def test_import_bad_csv_leaves_nothing(tmp_path):
    bad = tmp_path / 'bad.csv'
    bad.write_text('Timecode,BlendShapeCount,EyeBlinkLeft\n00:00:00:00.000,1,0.5\n')
    out = tmp_path / 'human'
    proc = run('import-csv', bad, '--out', out, check=False)
    assert proc.returncode == 2
    assert f'{bad}: missing blendshape columns' in proc.stderr
    assert not out.exists()


@pytest.mark.graph
def test_collect_with_the_ros_face(ros_domain, robot, tmp_path):
    """`face-retarget collect --face ros`: the CLI's collection loop, the face on the graph."""
    fast = tmp_path / 'nikola_fast.yaml'  # Nikola with a short settle time, same fingerprint
    # settle_time: the cap of auto settling and half the stall limit: frames come late on 2
    # busy cores.
    fast.write_text(re.sub(r'^settle_time: [0-9.]+', 'settle_time: 0.5',
                           (REPO / 'config' / 'nikola.yaml').read_text(), flags=re.M))
    (tmp_path / 'nikola_fast_sim.yaml').write_text((REPO / 'config' / 'nikola_sim.yaml').read_text())
    assert 'settle_time: 0.5' in fast.read_text()
    face = [(exe, params | {'robot': str(fast)}) for exe, params in ROS_FACE]
    out = tmp_path / 'cli_bag'
    with node_processes(ros_domain, face, tmp_path):
        wait_face_follows(ros_domain, robot)
        result = subprocess.run(
            [str(VENV_BIN / 'face-retarget'), 'collect', '--face', 'ros', '--robot', str(fast),
             '--samples', '12', '--seed', '2', '--out', str(out), '--quiet'],
            capture_output=True, text=True, env=ros_env(ros_domain), timeout=120)
    assert result.returncode == 0, result.stderr
    data = load_collection_bag(out)
    np.testing.assert_array_equal(data.commands, sample_commands_at(robot, 2, 0, 12))
    expected = make_virtual_face(robot, seed=0).expected(data.commands)
    assert np.abs(data.observed - expected).max() < 0.06


def test_collect_ros_face_without_a_graph_fails_in_one_line(ros_domain, tmp_path):
    result = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'collect', '--face', 'ros', '--samples', '2',
         '--out', str(tmp_path / 'bag'), '--quiet'],
        capture_output=True, text=True, env=ros_env(ros_domain, FACE_RETARGET_DISCOVERY_TIMEOUT='1'),
        timeout=60)
    assert result.returncode == 2, result.stderr
    assert 'face-retarget collect: error: --face ros: no driver on commands/direct' in result.stderr
    assert 'Traceback' not in result.stderr


ACTIVE = ['--strategy', 'active', '--first-round', '60', '--round-size', '40',
          '--round-epochs', '3', '--round-threads', '1']


def test_active_collection_killed_inside_a_round_resumes_with_its_plan(tmp_path):
    """`collect --strategy active`: rounds printed and in the metadata; killed inside a trained
    round, the resumed run sends the rest of that round's plan, nothing twice, nothing lost."""
    import torch

    from face_retarget.sampling.active import STATE_FILE

    take = write_take(tmp_path / 'take.csv')
    out = tmp_path / 'c'
    args = [*TOOL, 'collect', '--face', 'external_face:make_face', '--samples', '200',
            '--seed', '2', '--checkpoint-every', '10', '--out', str(out), '--quiet',
            '--prior', str(take), *ACTIVE]
    env = dict(os.environ, PYTHONPATH=str(SUPPORT), EXTERNAL_FACE_DELAY='0.01')
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert wait_until(lambda: (out / 'metadata.yaml').exists() and int(
        bag_custom_data(out).get('samples_committed', 0)) >= 110, 90), 'no checkpoint of 110'
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    committed = int(bag_custom_data(out)['samples_committed'])
    state = torch.load(out / STATE_FILE, weights_only=True)
    start, plan = int(state['start']), state['plan'].numpy()
    assert start <= committed < 200
    before = load_collection_bag(out).commands
    proc = run('collect', '--samples', 200, '--seed', 2, '--out', out, '--resume',
               '--face', 'external_face:make_face', '--prior', take, *ACTIVE)
    assert 'strategy active, prior take.csv' in proc.stdout
    assert re.search(r'round 4 at sample 180: trained [0-9.]+ s', proc.stdout), proc.stdout
    assert 'breaking the skin rule or a range: 0' in proc.stdout
    data = load_collection_bag(out)
    assert data.commands.shape[0] == 200
    np.testing.assert_array_equal(data.commands[:committed], before)
    end = min(200, start + plan.shape[0])
    np.testing.assert_array_equal(data.commands[committed:end], plan[committed - start:end - start])
    assert bag_custom_data(out)['complete'] == 'true'


@pytest.mark.parametrize('extra,needle', [
    (['--samples', '50'], '--samples 50 is smaller than one round'),
    (['--prior', 'PRIOR_DIR/alex_rom_4.csv'], 'alex_rom_4.csv: held out for evaluation'),
    (['--prior', 'PRIOR_DIR/notes.csv'], 'notes.csv: missing column Timecode'),
    (['--disagreement-share', '0.5'], 'disagreement shares must be in [0, 1] and sum to <= 1'),
    (['--disagreement-share', '0.4', '--random-share', '0.2', '--committee', '1'],
     'committee of at least 2'),
])
def test_bad_active_input_is_one_line_error(tmp_path, extra, needle):
    write_take(tmp_path / 'alex_rom_4.csv')
    (tmp_path / 'notes.csv').write_text('a,b\n1,2\n')
    extra = [e.replace('PRIOR_DIR', str(tmp_path)) for e in extra]
    out = tmp_path / 'c'
    proc = run('collect', '--samples', 100, '--out', out, *ACTIVE, *extra, check=False)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
