"""The whole retargeting graph in separate processes, fed a committed human bag over TCP.

stream (face-retarget stream) -> blendshape_ingest -> calibration (+ service call) -> optimiser
-> safety_filter -> nikola_driver -> virtual_face; this test process watches every topic. One
graph serves several checks (DDS discovery is the slow part): bad TCP input first, then the
calibrate service before and after frames, then the human take.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import threading
import time

import numpy as np
import pytest
from support import BAGS, VENV_BIN, TopicRecorder, node_processes, ros_context, ros_env, spin_until

from face_retarget.face import arkit
from face_retarget.face.arkit import calibrate
from face_retarget.method.model import load_model

pytestmark = [pytest.mark.process, pytest.mark.graph]

HUMAN_BAG = BAGS / 'human_alex_rom_3_12s'
RAW = 'blendshapes/raw'


def _record_the_graph(node, executor) -> TopicRecorder:
    return TopicRecorder(
        node, executor,
        sensor=['blendshapes/raw', 'blendshapes/target', 'blendshapes/observed'],
        command=['commands/solved', 'commands/safe', 'commands/applied'],
        latched=['calibration/neutral'])


def _tcp_exchange(port: int, lines: list[bytes]) -> list[dict]:
    with socket.create_connection(('127.0.0.1', port), timeout=5) as sock:
        answers = []
        buf = b''
        for line in lines:
            sock.sendall(line)
            while b'\n' not in buf:
                chunk = sock.recv(65536)
                assert chunk, 'ingest closed the connection'
                buf += chunk
            answer, buf = buf.split(b'\n', 1)
            answers.append(json.loads(answer))
        return answers


def _frame(values: dict, t: float = 1.0) -> bytes:
    return (json.dumps({'t': t, 'blendshapes': values}) + '\n').encode()


def _call_calibrate(node, executor):
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, 'calibrate')
    assert spin_until(executor, client.service_is_ready, 20), 'no calibrate service'
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, 10), 'calibrate did not answer'
    return future.result()


def test_graph_replays_human_take(ros_domain, trained_model, robot, tmp_path):
    started_wall = time.time()
    good = arkit.to_mapping(np.full(52, 0.2))
    with node_processes(ros_domain, [
        ('blendshape_ingest', {'protocol': 'tcp_json', 'port': 0}),
        ('calibration', {}),
        ('optimiser', {'model': str(trained_model), 'steps': 60, 'warm_steps': 20,
                       'torch_threads': 1}),
        ('safety_filter', {}),
        ('nikola_driver', {'backend': 'sim', 'watchdog_timeout': 2.0}),
        ('virtual_face', {'camera_rate': 30.0}),
    ], tmp_path) as procs, ros_context(ros_domain) as (node, executor):
        rec = _record_the_graph(node, executor)
        procs['blendshape_ingest'].wait_for_output('listening for tcp_json')
        port = int(re.search(r'listening for tcp_json on [\d.]+:(\d+)',
                             procs['blendshape_ingest'].output()).group(1))

        # ---- a service call before any frame fails, saying why
        result = _call_calibrate(node, executor)
        assert not result.success and 'no blendshape frames received yet' in result.message

        # ---- bad frames: each refused with its reason, nothing published, node keeps serving
        assert rec.wait_for('commands/applied', timeout=20)
        nan_line = b'{"t": 2, "blendshapes": {' + b', '.join(
            f'"{n}": {"NaN" if i == 3 else 0.1}'.encode() for i, n in enumerate(arkit.ARKIT_NAMES)) + b'}}\n'
        bad = [
            (b'this is not json\n', 'not JSON'),
            (_frame(good | {'eyeBlinkLeftt': 0.1}), "unknown ARKit blendshape name 'eyeBlinkLeftt'"),
            (_frame({k: v for k, v in good.items() if k != 'jawOpen'}), 'missing blendshapes: jawOpen'),
            (nan_line, 'NaN or inf'),
            (_frame(good | {'jawOpen': 7.5}), 'jawOpen is 7.5, outside [0, 1]'),
            (b'{"t": 1, "pad": "' + b'x' * 20000 + b'"}\n', 'exceeds the limit'),
            (b'[1, 2, 3]\n', 'expected a JSON object'),
        ]
        # Every node up and matched with the recorder: what they publish from now on arrives.
        assert rec.wait_for_publishers(60), {t: s.get_publisher_count()
                                             for t, s in rec.subscriptions.items()}
        # The recorder seeing the ingest's publisher does not mean that publisher has matched
        # the recorder yet (discovery runs both ways), and a best-effort frame sent before it
        # has is lost. So a probe frame must be seen arriving first. Each try has its own
        # value, and one writer's frames arrive in order: no earlier try can come after it.
        for attempt in range(10):
            probe, start = 0.3 + 0.01 * attempt, rec.count(RAW)
            _tcp_exchange(port, [_frame(arkit.to_mapping(np.full(52, probe)), t=3.0 + 0.01 * attempt)])
            if rec.wait_for(RAW, start=start, timeout=3,
                            predicate=lambda v, p=probe: np.allclose(v, p, atol=1e-6)):
                break
        else:
            pytest.fail('no frame of the ingest reached the recorder')
        before = rec.count(RAW)
        answers = _tcp_exchange(port, [line for line, _ in bad] + [_frame(good, t=3.5)])
        for (line, reason), answer in zip(bad, answers):
            assert answer['commands'] is None and reason in answer['error'], (line[:60], answer)
        # The good frame went last on the connection, so a bad frame published by mistake
        # would arrive before it: once it is in, everything published for these lines is.
        assert rec.wait_for(RAW, start=before, timeout=5,
                            predicate=lambda v: np.allclose(v, 0.2, atol=1e-6)), 'good frame lost'
        after = rec.values(RAW, start=before)
        assert len(after) == 1, 'only the one good frame may be published'
        np.testing.assert_allclose(after[0], 0.2, atol=1e-6)
        assert answers[-1]['ack'] == 3.5 and 'error' not in answers[-1]
        # Accepted, but nothing is solved before calibration: no commands yet, and it says so.
        assert answers[-1]['commands'] is None and 'no safe commands yet' in answers[-1]['note']

        # ---- stream the committed human take; calibrate on its still first frame
        raw_before = rec.count(RAW)
        stream = subprocess.Popen(
            [str(VENV_BIN / 'face-retarget'), 'stream', '--bag', str(HUMAN_BAG), '--port', str(port),
             '--protocol', 'tcp_json', '--speed', '2', '--hold-first', '2.5'],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_env(ros_domain))
        # The stream's process starts (imports) first: slow on a loaded machine.
        assert rec.wait_for(RAW, 4, start=raw_before, timeout=60), stream.poll()
        box = {}
        calib = threading.Thread(target=lambda: box.update(r=_call_calibrate(node, executor)))
        calib.start()
        calib.join(15)
        assert box['r'].success, box['r'].message
        calibrated_at = time.monotonic()
        assert rec.wait_until(lambda: stream.poll() is not None, 40)
        out, err = stream.communicate()
        assert stream.returncode == 0, err
        # ---- the phone stopped: a calibration now is refused, saying so. (Its second of
        # sampling spins the executor: the last frames through the graph arrive meanwhile.)
        result = _call_calibrate(node, executor)
        assert not result.success and 'frames stopped coming' in result.message, result.message
        ingest_log = procs['blendshape_ingest'].output()
    # Rate-limited warnings that say why (and which client).
    assert 'dropped frame from 127.0.0.1:' in ingest_log and 'not JSON' in ingest_log

    print(out)  # the stream's own summary: frames sent / skipped / answered, round trips
    stats = dict(re.findall(r'(\w+) (\d+)', out.splitlines()[0].split(':', 2)[-1]))
    assert int(stats['with_commands']) > 10 and int(stats['refused']) == 0, out

    # ---- what arrived on each topic
    neutral = rec.values('calibration/neutral')[-1]
    first_frame = rec.values(RAW)[raw_before]
    np.testing.assert_allclose(neutral, first_frame, atol=1e-6)  # the held still face
    for topic, size, label in [('blendshapes/raw', 52, 'blendshapes'),
                               ('blendshapes/target', 52, 'blendshapes'),
                               ('blendshapes/observed', 52, 'blendshapes'),
                               ('commands/solved', robot.num_actuators, 'actuators'),
                               ('commands/safe', robot.num_actuators, 'actuators'),
                               ('commands/applied', robot.num_actuators, 'actuators')]:
        assert rec.count(topic) > 0, topic
        assert {m.values.size for m in rec.messages(topic)} == {size}, topic
        assert {m.label for m in rec.messages(topic)} == {label}, topic
    # Each message keeps when its publisher sent it (the DDS source timestamp, wall clock).
    for topic in ('commands/applied', 'blendshapes/target'):
        sent = np.array([m.sent for m in rec.messages(topic)])
        assert np.isfinite(sent).all() and started_wall <= sent.min() <= sent.max() <= time.time()
        assert len(rec.sent_between(topic, sent.min(), sent.max())) == sent.size
        assert len(rec.sent_between(topic, started_wall - 60, started_wall)) == 0
    for topic in ('blendshapes/raw', 'blendshapes/target', 'blendshapes/observed'):
        values = rec.values(topic)
        assert values.min() >= 0 and values.max() <= 1, topic
    # Targets are raw minus the neutral: the take's frames, calibrated.
    raw = rec.values(RAW, start=raw_before)
    target = rec.values('blendshapes/target')
    assert target.max() > 0.3, 'the take has expressions'
    expected = {tuple(np.round(calibrate(r, neutral), 4)) for r in raw}
    assert all(tuple(np.round(t, 4)) in expected for t in target)
    for topic in ('commands/safe', 'commands/applied'):
        commands = rec.values(topic)
        assert not robot.violations(commands).any(), f'{topic} breaks a range or the skin rule'
        np.testing.assert_array_equal(commands, np.rint(commands))
    assert rec.count('commands/solved') > 10

    # ---- the virtual face follows: its calibrated reading is nearer the target than rest is,
    # overall and on the shapes the target asks for (> 0.1; many human shapes are out of the
    # robot's reach, so the overall gain is smaller)
    default = load_model(trained_model).robot_default
    t_times = np.array([m.at for m in rec.messages('blendshapes/target')])
    errors, rest_errors, active_errors, active_rest = [], [], [], []
    for t_obs, obs, *_ in rec.messages('blendshapes/observed'):
        if t_obs < calibrated_at + 1.0:
            continue
        k = np.searchsorted(t_times, t_obs - 0.3) - 1  # the target ~0.3 s earlier (graph lag)
        if k < 0 or target[k].mean() < 0.02:
            continue
        gap = np.abs(calibrate(obs, default) - target[k])
        errors.append(gap.mean())
        rest_errors.append(target[k].mean())  # a face at rest reads 0 once calibrated
        active = target[k] > 0.1
        active_errors.append(gap[active].mean())
        active_rest.append(target[k][active].mean())
    assert len(errors) > 20
    assert np.mean(errors) < np.mean(rest_errors), (np.mean(errors), np.mean(rest_errors))
    print(f'graph tracking: mean |reading - target| {np.mean(errors):.4f} vs {np.mean(rest_errors):.4f} '
          f'at rest; on active shapes {np.mean(active_errors):.4f} vs {np.mean(active_rest):.4f}; '
          f'{rec.count("commands/solved")} solves, {rec.count("blendshapes/target")} targets')
    assert np.mean(active_errors) < 0.85 * np.mean(active_rest), (
        np.mean(active_errors), np.mean(active_rest))
