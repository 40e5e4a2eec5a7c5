"""`calibration` keeps calibrating live frames while its 1 s `calibrate` service samples.

The service waits about a second for its ten frames. It must not hold up the 60 Hz stream
meanwhile: a blocking service (or an executor too slow for the rate) starves every node
downstream for that second.
"""

from __future__ import annotations

import time

import numpy as np
from support import node_processes, ros_context, spin_until


def test_targets_keep_flowing_during_a_calibrate_call(ros_domain, tmp_path):
    from std_msgs.msg import Float32MultiArray
    from std_srvs.srv import Trigger

    from face_retarget.nodes.common import LATCHED_QOS, SENSOR_QOS, to_msg

    with node_processes(ros_domain, [('calibration', {'frames': 10, 'interval': 0.1})],
                        tmp_path), ros_context(ros_domain) as (node, executor):
        targets: list[tuple[float, np.ndarray]] = []
        neutrals: list[np.ndarray] = []
        node.create_subscription(
            Float32MultiArray, 'blendshapes/target',
            lambda m: targets.append((time.monotonic(), np.asarray(m.data))), SENSOR_QOS)
        node.create_subscription(Float32MultiArray, 'calibration/neutral',
                                 lambda m: neutrals.append(np.asarray(m.data)), LATCHED_QOS)
        raw = node.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        client = node.create_client(Trigger, 'calibrate')
        assert spin_until(executor, lambda: raw.get_subscription_count() > 0
                          and client.service_is_ready(), 30)

        def call_while_streaming(face: np.ndarray) -> tuple[Trigger.Response, int, float, float]:
            """Stream `face` at 60 Hz around one calibrate call; frames sent during the call."""
            def send_one(k: int, start: float) -> None:
                raw.publish(to_msg(face, 'blendshapes'))
                while (left := start + (k + 1) / 60 - time.monotonic()) > 0:
                    executor.spin_once(timeout_sec=left)

            start = time.monotonic()
            for k in range(12):  # frames already flowing when the button is pressed
                send_one(k, start)
            future = client.call_async(Trigger.Request())
            began, sent = time.monotonic(), 0
            while not future.done() and time.monotonic() - began < 10:
                send_one(sent, began)
                sent += 1
            assert future.done(), 'calibrate did not answer while frames were streaming'
            return future.result(), sent, began, time.monotonic()

        # First call: sets the neutral (no targets before it exists).
        neutral = np.full(52, 0.1)
        first, _, began, ended = call_while_streaming(neutral)
        assert first.success, first.message
        assert 0.8 < ended - began < 3.0, 'ten frames 0.1 s apart take about 0.9 s'
        assert spin_until(executor, lambda: len(neutrals) > 0, 5)
        np.testing.assert_allclose(neutrals[-1], neutral, atol=1e-6)

        # Second call: targets go on being published during the whole call.
        smile = neutral.copy()
        smile[23] = 0.6
        targets.clear()
        second, sent, began, ended = call_while_streaming(smile)
        assert second.success, second.message
        during = [t for at, t in targets if began <= at <= ended]
        assert sent >= 40, (sent, ended - began)
        assert len(during) >= 0.8 * sent, f'{len(during)} targets for {sent} frames during the call'
        np.testing.assert_allclose(during[len(during) // 2][23], 0.5, atol=1e-6)  # raw - neutral
        gaps = np.diff([at for at, _ in targets if began <= at <= ended])
        assert gaps.max() < 0.25, f'targets stalled for {gaps.max():.2f} s during the call'

        # A third call is still sampling when the node is stopped: leaving the block SIGINTs
        # it, and node_processes requires a clean exit (status 0, no traceback).
        client.call_async(Trigger.Request())
        spin_until(executor, lambda: False, 0.3)
