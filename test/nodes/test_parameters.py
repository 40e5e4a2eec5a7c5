"""Parameters set at run time through the real parameter services (rcl_interfaces/srv/
SetParameters) of node processes: read-only ones and bad values are refused with a reason, and
honoured ones change what the node does."""

from __future__ import annotations

import re

import numpy as np
import pytest
from support import node_processes, ros_context, spin_until
from support.sockets import LineClient

from face_retarget.live.ingest import encode_json_frame
from face_retarget.testing.parameters import ParameterClient

pytestmark = [pytest.mark.process, pytest.mark.graph]


def _rate(executor, sent: list[float], count: int = 20) -> float:
    """Messages per second over the next `count` messages from now, by when the publisher
    sent them (DDS source timestamps): arrival times bunch up on a loaded machine."""
    start = len(sent)
    assert spin_until(executor, lambda: len(sent) >= start + count + 1, 30)
    window = sent[start + 1:start + count + 1]
    return (len(window) - 1) / (window[-1] - window[0])


def test_parameters_are_refused_with_a_reason_or_take_effect_at_run_time(
        ros_domain, robot, tmp_path):
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, to_msg

    with node_processes(ros_domain, [
        ('safety_filter', {}),
        ('nikola_driver', {'watchdog_timeout': 600.0, 'control_rate': 20.0}),
        ('blendshape_ingest', {'port': 0, 'answer_wait': 0.0}),
    ], tmp_path) as procs, ros_context(ros_domain) as (node, executor):
        params = ParameterClient(node, executor)
        safe: list[np.ndarray] = []
        applied: list[float] = []     # when the driver sent each commands/applied
        node.create_subscription(Float32MultiArray, 'commands/safe',
                                 lambda m: safe.append(np.asarray(m.data)), COMMAND_QOS)
        node.create_subscription(Float32MultiArray, 'commands/applied',
                                 lambda m, info: applied.append(info['source_timestamp'] * 1e-9),
                                 COMMAND_QOS)
        solved = node.create_publisher(Float32MultiArray, 'commands/solved', COMMAND_QOS)
        assert spin_until(executor, lambda: solved.get_subscription_count() > 0
                          and len(applied) > 0, 30)

        # ---- refused, each with its reason: read-only, out of range, wrong type, bad value
        results = params.set('nikola_driver', robot='/elsewhere/robot.yaml')
        assert not results[0].successful and 'read-only' in results[0].reason
        results = params.set('blendshape_ingest', port=6000)
        assert not results[0].successful and 'read-only' in results[0].reason
        results = params.set('nikola_driver', control_rate=5000.0)
        assert not results[0].successful and 'control_rate out of range' in results[0].reason
        results = params.set('nikola_driver', control_rate=100)
        assert not results[0].successful and 'Wrong parameter type' in results[0].reason
        results = params.set('blendshape_ingest', allowed_clients=['10.0.0.1', 'the phone'])
        assert not results[0].successful
        assert "'the phone' is not an IP address or network" in results[0].reason
        assert not params.set('safety_filter', max_step=-1.0)[0].successful
        results = params.set('nikola_driver', smoothing='kalman')
        assert not results[0].successful and "'kalman' is not one of" in results[0].reason
        assert all(r.successful for r in params.set('nikola_driver', smoothing='critically_damped',
                                                    lead=0.015))

        # ---- safety_filter max_step: off at start, then the next step is limited by it
        far = robot.make_safe(robot.upper)
        for commands in (robot.rest, far):
            solved.publish(to_msg(commands, 'actuators'))
        assert spin_until(executor, lambda: len(safe) >= 2, 10)
        np.testing.assert_array_equal(safe[-1], far)  # a full jump: no limit yet
        assert params.set('safety_filter', max_step=10.0)[0].successful
        solved.publish(to_msg(robot.rest, 'actuators'))
        assert spin_until(executor, lambda: len(safe) >= 3, 10)
        step = np.abs(safe[-1] - far)
        assert 0 < step.max() <= 10.0 and not robot.violations(safe[-1]).any()

        # ---- nikola_driver control_rate: the refused 5000 changed nothing; 100 Hz does
        before = _rate(executor, applied)
        assert params.set('nikola_driver', control_rate=100.0)[0].successful
        after = _rate(executor, applied, count=40)
        assert 15.0 < before < 25.0, before
        assert after > 2.5 * before, (before, after)

        # ---- blendshape_ingest max_clients: fewer slots from the next connection on
        ingest = procs['blendshape_ingest']
        port = int(re.search(r'listening for tcp_json on [\d.]+:(\d+)',
                             ingest.wait_for_output('listening for tcp_json')).group(1))
        assert params.set('blendshape_ingest', max_clients=1)[0].successful
        phone = LineClient(port)
        phone.send(encode_json_frame(1.0, np.full(52, 0.1)))
        assert phone.answer()['ack'] == 1.0
        second = LineClient(port)
        assert second.closed_by_server() == b''
        phone.close()
        second.close()
        log = ingest.output()
    assert 'max_clients (1) connections open' in log
    assert 'parameter max_clients set to 1' in log
    driver_log = procs['nikola_driver'].output()
    assert "parameter smoothing set to 'critically_damped'" in driver_log
