"""The optimiser process survives solves that raise: it logs why and answers the next target
(the worker thread used to die, and the node went silent)."""

from __future__ import annotations

import numpy as np
import pytest
from support import node_processes, ros_context, spin_until
from support.models import intact_target, orphan_target, truncated_train_set_model

pytestmark = [pytest.mark.process, pytest.mark.graph]


def test_a_failing_solve_is_logged_and_the_next_target_is_answered(ros_domain, robot, tmp_path):
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, SENSOR_QOS, to_msg

    model = truncated_train_set_model(tmp_path / 'truncated.pt', robot)
    with node_processes(ros_domain, [
        ('optimiser', {'model': str(model), 'warm_threshold': 0.0, 'torch_threads': 1}),
    ], tmp_path) as procs, ros_context(ros_domain) as (node, executor):
        optimiser = procs['optimiser']
        solved: list[np.ndarray] = []
        node.create_subscription(Float32MultiArray, 'commands/solved',
                                 lambda m: solved.append(np.asarray(m.data)), COMMAND_QOS)
        target = node.create_publisher(Float32MultiArray, 'blendshapes/target', SENSOR_QOS)
        assert spin_until(executor, lambda: target.get_subscription_count() > 0
                          and node.count_publishers('commands/solved') > 0, 60)

        def publish_until(values: np.ndarray, condition) -> None:
            """Publish a target every 0.2 s until `condition()` (best effort may drop one)."""
            assert spin_until(executor, lambda: target.publish(to_msg(values, 'blendshapes'))
                              or condition(), 60, step=0.2)

        def failures() -> int:  # logged ones: the same failure is logged once per 2 s
            return optimiser.output().count('solve failed, target dropped')

        publish_until(orphan_target(), lambda: failures() >= 1)
        assert 'solve failed, target dropped (IndexError: index 8 is out of bounds' in \
            optimiser.output()
        publish_until(intact_target(), lambda: len(solved) >= 1)
        assert not robot.violations(solved[-1]).any()
        count = len(solved)
        publish_until(orphan_target(), lambda: failures() >= 2)  # fails again: still there
        publish_until(intact_target(), lambda: len(solved) > count)  # and answers again
        log = optimiser.output()
    assert 'still serving the next target' in log
