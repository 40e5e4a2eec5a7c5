"""The middle of the graph, each node fed directly by this test: automatic neutral tracking in
`calibration`, `safety_filter` against hostile input, `optimiser` solving only the newest."""

from __future__ import annotations

import numpy as np
import torch
from support import node_processes, ros_context, spin_until

from face_retarget import load_retargeter


def test_calibration_safety_filter_and_optimiser(ros_domain, robot, trained_model, tmp_path):
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS, to_msg

    with node_processes(ros_domain, [
        ('calibration', {'auto_neutral': True, 'interval': 0.02, 'frames': 5}),
        ('safety_filter', {'max_step': 40.0}),
        # Its own namespace: calibration's targets must not reach it, nor its commands the filter.
        ('optimiser', {'model': str(trained_model), 'steps': 150, 'warm_threshold': 0.0,
                       'torch_threads': 1}, '/opt'),
    ], tmp_path), ros_context(ros_domain) as (node, executor):
        got = {'blendshapes/target': [], 'calibration/neutral': [], 'commands/safe': [],
               '/opt/commands/solved': []}
        qos = {'blendshapes/target': SENSOR_QOS, 'calibration/neutral': LATCHED_QOS,
               'commands/safe': COMMAND_QOS, '/opt/commands/solved': COMMAND_QOS}
        for topic in got:
            node.create_subscription(Float32MultiArray, topic,
                                     lambda m, t=topic: got[t].append(np.asarray(m.data)), qos[topic])
        raw = node.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        solved = node.create_publisher(Float32MultiArray, 'commands/solved', COMMAND_QOS)
        target = node.create_publisher(Float32MultiArray, '/opt/blendshapes/target', SENSOR_QOS)
        assert spin_until(executor, lambda: raw.get_subscription_count() > 0
                          and solved.get_subscription_count() > 0
                          and target.get_subscription_count() > 0, 30)
        spin_until(executor, lambda: False, 0.5)

        # ---- auto_neutral: a still face becomes the neutral without any calibrate call
        neutral = np.full(52, 0.1)
        smile = neutral.copy()
        smile[23] = 0.9
        for _ in range(40):
            raw.publish(to_msg(neutral, 'blendshapes'))
            spin_until(executor, lambda: False, 0.025)
        assert spin_until(executor, lambda: len(got['calibration/neutral']) > 0, 5)
        np.testing.assert_allclose(got['calibration/neutral'][-1], neutral, atol=1e-6)
        raw.publish(to_msg(smile, 'blendshapes'))
        assert spin_until(executor, lambda: any(t[23] > 0.7 for t in got['blendshapes/target']), 5)
        t = next(t for t in got['blendshapes/target'] if t[23] > 0.7)
        np.testing.assert_allclose(t[23], 0.8, atol=1e-6)
        assert np.abs(np.delete(t, 23)).max() < 1e-6  # raw - neutral, clipped at 0

        # ---- safety filter: hostile input is dropped or corrected, never passed on
        got['commands/safe'].clear()
        i, j = robot.antagonistic_pairs[0]
        tearing = robot.rest.copy()
        tearing[i], tearing[j] = 200, 120                # both sides of a pair
        wild = np.full(robot.num_actuators, 1e6)         # far out of range
        for bad in (np.zeros(3), np.full(robot.num_actuators, np.nan)):
            solved.publish(to_msg(bad, 'actuators'))
        for good in (tearing, wild, robot.rest):
            solved.publish(to_msg(good, 'actuators'))
        assert spin_until(executor, lambda: len(got['commands/safe']) >= 3, 5)
        spin_until(executor, lambda: False, 0.3)
        out = np.stack(got['commands/safe'])
        assert out.shape == (3, robot.num_actuators), 'wrong sizes and NaN are dropped'
        assert not robot.violations(out).any()
        np.testing.assert_array_equal(out[0], robot.make_safe(tearing))  # the first passes as is
        assert out[0][i] == robot.lower[i] + 80 and out[0][j] == robot.lower[j]
        assert np.abs(np.diff(out, axis=0)).max() <= 40  # max_step per message

        # ---- optimiser: a burst of targets; only the newest gets solved, not a backlog
        rng = np.random.default_rng(4)
        burst = rng.uniform(0, 0.6, size=(30, 52))
        got['/opt/commands/solved'].clear()
        for row in burst:
            target.publish(to_msg(row, 'blendshapes'))
        spin_until(executor, lambda: False, 0.1)
        target.publish(to_msg(burst[-1], 'blendshapes'))  # the newest, sent again after a pause
        assert spin_until(executor, lambda: len(got['/opt/commands/solved']) > 0, 30)
        last_count = -1
        while len(got['/opt/commands/solved']) != last_count:  # until the optimiser is idle
            last_count = len(got['/opt/commands/solved'])
            spin_until(executor, lambda: False, 1.5)
    assert 1 <= len(got['/opt/commands/solved']) < len(burst)
    torch.set_num_threads(1)
    retargeter = load_retargeter(trained_model, robot=robot)
    retargeter.steps = 150
    expected = retargeter.solve(burst[-1:].astype(np.float32))[0]
    assert np.abs(got['/opt/commands/solved'][-1] - expected).max() <= 1
