"""`calibration` keeps calibrating live frames while its 1 s `calibrate` service samples.

The service waits about a second for its ten frames. It must not hold up the 60 Hz stream
meanwhile: a blocking service (or an executor too slow for the rate) starves every node
downstream for that second.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from support import Pacer, TopicRecorder, node_processes, ros_context, spin_pause, spin_until

pytestmark = [pytest.mark.process, pytest.mark.graph]

TARGET = 'blendshapes/target'
NEUTRAL = 'calibration/neutral'


def test_targets_keep_flowing_during_a_calibrate_call(ros_domain, tmp_path):
    from std_msgs.msg import Float32MultiArray
    from std_srvs.srv import Trigger

    from face_retarget.nodes.common import SENSOR_QOS, to_msg

    with node_processes(ros_domain, [('calibration', {'frames': 10, 'interval': 0.1})],
                        tmp_path), ros_context(ros_domain) as (node, executor):
        rec = TopicRecorder(node, executor, sensor=[TARGET], latched=[NEUTRAL])
        raw = node.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        client = node.create_client(Trigger, 'calibrate')
        assert spin_until(executor, lambda: raw.get_subscription_count() > 0
                          and client.service_is_ready(), 30)
        assert rec.wait_for_publishers(30)

        def stream(face: np.ndarray, pacer: Pacer) -> None:
            """One frame of a phone streaming at 60 Hz (pacing a sender: the rate is the test)."""
            raw.publish(to_msg(face, 'blendshapes'))
            pacer.wait()

        def call_while_streaming(face: np.ndarray) -> tuple[Trigger.Response, int, float, float]:
            """Stream `face` at 60 Hz around one calibrate call; frames sent during the call."""
            pacer = Pacer(60.0, spin_pause(executor))
            for _ in range(12):  # frames already flowing when the button is pressed
                stream(face, pacer)
            future = client.call_async(Trigger.Request())
            began, sent = time.monotonic(), 0
            pacer = Pacer(60.0, spin_pause(executor))
            while not future.done() and time.monotonic() - began < 10:
                stream(face, pacer)
                sent += 1
            assert future.done(), 'calibrate did not answer while frames were streaming'
            return future.result(), sent, began, time.monotonic()

        # First call: sets the neutral (no targets before it exists).
        neutral = np.full(52, 0.1)
        first, _, began, ended = call_while_streaming(neutral)
        assert first.success, first.message
        assert 0.8 < ended - began < 3.0, 'ten frames 0.1 s apart take about 0.9 s'
        assert rec.wait_for(NEUTRAL, timeout=5)
        np.testing.assert_allclose(rec.values(NEUTRAL)[-1], neutral, atol=1e-6)

        # Second call: targets go on being published during the whole call.
        smile = neutral.copy()
        smile[23] = 0.6
        rec.clear(TARGET)
        second, sent, began, ended = call_while_streaming(smile)
        assert second.success, second.message
        during = [m.values for m in rec.messages(TARGET) if began <= m.at <= ended]
        assert sent >= 40, (sent, ended - began)
        assert len(during) >= 0.8 * sent, f'{len(during)} targets for {sent} frames during the call'
        np.testing.assert_allclose(during[len(during) // 2][23], 0.5, atol=1e-6)  # raw - neutral
        gaps = np.diff([m.at for m in rec.messages(TARGET) if began <= m.at <= ended])
        assert gaps.max() < 0.25, f'targets stalled for {gaps.max():.2f} s during the call'

        # A third call is still sampling when the node is stopped: leaving the block SIGINTs
        # it, and node_processes requires a clean exit (status 0, no traceback).
        # The phone streams on for 18 frames (0.3 s of the call's 0.9 s), so that the call has
        # frames to sample and is mid-way when the node stops (nothing observable marks it).
        third = client.call_async(Trigger.Request())
        pacer = Pacer(60.0, spin_pause(executor))
        for _ in range(18):
            stream(smile, pacer)
        assert not third.done(), 'the third call was meant to be still sampling'
