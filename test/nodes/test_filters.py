"""The middle of the graph, each node fed directly by this test: automatic neutral tracking in
`calibration`, `safety_filter` against hostile input, `optimiser` solving only the newest."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support import Pacer, TopicRecorder, node_processes, ros_context, spin_pause, wait_for_subscribers

from face_retarget import load_retargeter
from face_retarget.live.safety import SkinSafetyFilter

pytestmark = [pytest.mark.process, pytest.mark.graph]

SOLVED = '/opt/commands/solved'


def test_calibration_safety_filter_and_optimiser(ros_domain, robot, trained_model, tmp_path):
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, SENSOR_QOS, to_msg

    # What the optimiser must answer: the newest target of a burst, then a later one.
    rng = np.random.default_rng(4)
    burst = rng.uniform(0, 0.6, size=(30, 52))
    later = rng.uniform(0, 0.6, size=(1, 52))
    torch.set_num_threads(1)
    retargeter = load_retargeter(trained_model, robot=robot)
    retargeter.steps = 150
    expected, expected_later = (retargeter.solve(t.astype(np.float32))[0] for t in (burst[-1:], later))

    def solution_of(commands):
        return lambda v: np.abs(v - commands).max() <= 1

    with node_processes(ros_domain, [
        ('calibration', {'auto_neutral': True, 'interval': 0.02, 'frames': 5}),
        ('safety_filter', {'max_step': 40.0}),
        # Its own namespace: calibration's targets must not reach it, nor its commands the filter.
        ('optimiser', {'model': str(trained_model), 'steps': 150, 'warm_threshold': 0.0,
                       'torch_threads': 1}, '/opt'),
    ], tmp_path), ros_context(ros_domain) as (node, executor):
        rec = TopicRecorder(node, executor, sensor=['blendshapes/target'], latched=['calibration/neutral'],
                            command=['commands/safe', SOLVED])
        raw = node.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        solved = node.create_publisher(Float32MultiArray, 'commands/solved', COMMAND_QOS)
        target = node.create_publisher(Float32MultiArray, '/opt/blendshapes/target', SENSOR_QOS)
        # Both ways matched: the nodes hear this test, and this test hears the nodes.
        assert all(wait_for_subscribers(pub, 30, executor) for pub in (raw, solved, target))
        assert rec.wait_for_publishers(30)

        # ---- auto_neutral: a still face becomes the neutral without any calibrate call
        neutral = np.full(52, 0.1)
        smile = neutral.copy()
        smile[23] = 0.9
        # A still face at 40 Hz: the tracker takes frames at least `interval` (0.02 s) apart
        # (pacing a sender, not waiting for anything).
        pacer = Pacer(40.0, spin_pause(executor))
        for _ in range(40):
            raw.publish(to_msg(neutral, 'blendshapes'))
            pacer.wait()
        assert rec.wait_for('calibration/neutral', timeout=5)
        np.testing.assert_allclose(rec.values('calibration/neutral')[-1], neutral, atol=1e-6)
        raw.publish(to_msg(smile, 'blendshapes'))
        assert rec.wait_for('blendshapes/target', predicate=lambda t: t[23] > 0.7, timeout=5)
        t = rec.matching('blendshapes/target', lambda t: t[23] > 0.7)[0].values
        np.testing.assert_allclose(t[23], 0.8, atol=1e-6)
        assert np.abs(np.delete(t, 23)).max() < 1e-6  # raw - neutral, clipped at 0

        # ---- safety filter: hostile input is dropped or corrected, never passed on
        rec.clear('commands/safe')
        i, j = robot.antagonistic_pairs[0]
        tearing = robot.rest.copy()
        tearing[i], tearing[j] = 200, 120                # both sides of a pair
        wild = np.full(robot.num_actuators, 1e6)         # far out of range
        for bad in (np.zeros(3), np.full(robot.num_actuators, np.nan)):
            solved.publish(to_msg(bad, 'actuators'))
        for good in (tearing, wild, robot.rest):
            solved.publish(to_msg(good, 'actuators'))
        # The answer to the last one (as the node's own filter computes it) ends the sequence:
        # the messages are reliable and in order, so a bad one passed on would come before it.
        reference = SkinSafetyFilter(robot, max_step=40.0)
        last = [reference.filter(c) for c in (tearing, wild, robot.rest)][-1]
        assert rec.wait_for('commands/safe', predicate=lambda v: np.array_equal(v, last), timeout=5)
        out = rec.values('commands/safe')
        assert out.shape == (3, robot.num_actuators), 'wrong sizes and NaN are dropped'
        assert not robot.violations(out).any()
        np.testing.assert_array_equal(out[0], robot.make_safe(tearing))  # the first passes as is
        assert out[0][i] == robot.lower[i] + 80 and out[0][j] == robot.lower[j]
        assert np.abs(np.diff(out, axis=0)).max() <= 40  # max_step per message

        # ---- optimiser: a burst of targets; only the newest gets solved, not a backlog
        rec.clear(SOLVED)
        for row in burst:
            target.publish(to_msg(row, 'blendshapes'))
        # Best effort may lose the newest of the burst: once the optimiser is at work on the
        # burst, send it again (it replaces whatever is still waiting).
        assert rec.wait_for(SOLVED, timeout=30)
        target.publish(to_msg(burst[-1], 'blendshapes'))
        assert rec.wait_for(SOLVED, predicate=solution_of(expected), timeout=30)
        # Idle means it has answered a target sent after the burst (sent again until one
        # arrives): everything solved before that answer is what the burst cost.
        for _ in range(30):
            target.publish(to_msg(later[0], 'blendshapes'))
            if rec.wait_for(SOLVED, predicate=solution_of(expected_later), timeout=1.0):
                break
        answered_later = [k for k, m in enumerate(rec.messages(SOLVED))
                          if solution_of(expected_later)(m.values)]
        assert answered_later, 'the optimiser never answered the target sent after the burst'
        for_burst = rec.values(SOLVED)[:answered_later[0]]
    assert 1 <= len(for_burst) < len(burst)
    assert solution_of(expected)(for_burst[-1])
