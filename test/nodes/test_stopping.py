"""How a node stops: SIGINT or SIGTERM while it is busy spinning ends it with exit 0 and no
traceback (nodes/common.run_node), every time.

Both signals used to reach rclpy's own handlers, which shut the context down from another
thread while the executor was building its wait set (an RCLError), or raised
KeyboardInterrupt inside rclpy's Task constructor (a traceback from Task.__del__ at exit).
Each was rare, so each signal is tried on several runs of the busiest node (virtual_face at
1000 frames a second) and of one that publishes from a timer (nikola_driver).
"""

from __future__ import annotations

import signal
import time

import pytest
from support import NodeProcess, TopicRecorder, assert_clean_exit, ros_context

pytestmark = [pytest.mark.process, pytest.mark.graph]

ROUNDS = 5


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_spinning_node_stops_cleanly_on_a_signal(ros_domain, tmp_path, signum):
    with ros_context(ros_domain) as (node, executor):
        rec = TopicRecorder(node, executor, sensor=['/face/blendshapes/observed'],
                            command=['/face/commands/applied'])
        def sent_since(topic: str, started: float, count: int) -> bool:
            # By send time: the last round's messages still queued in the reader are not these.
            return rec.wait_until(
                lambda: len(rec.sent_between(topic, started, float('inf'))) >= count, 30)

        for _ in range(ROUNDS):
            started = time.time()
            procs = [NodeProcess('virtual_face', ros_domain, {'camera_rate': 1000.0},
                                 log_dir=tmp_path),
                     NodeProcess('nikola_driver', ros_domain, None,
                                 log_dir=tmp_path)]
            try:
                # Stopped only once each is busy: frames out, commands out.
                assert sent_since('/face/blendshapes/observed', started, 20)
                assert sent_since('/face/commands/applied', started, 2)
            finally:
                # Every process is stopped before any exit is judged: one left running would
                # stay on this domain and disturb later tests.
                stopped = [(proc.name, *proc.stop(signum=signum)) for proc in procs]
            for name, code, out in stopped:
                assert_clean_exit(name, code, out)
