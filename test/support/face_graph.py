"""The face on a graph (nikola_driver + virtual_face) seen working before a test uses it.

Both nodes start together; until the virtual face's subscription has matched the driver's
commands/applied, the face reads rest whatever is commanded. A collector started then records
its first samples at rest. `wait_face_follows` drives the face through commands/direct and
waits until blendshapes/observed shows each command, ending at rest.
"""

from __future__ import annotations

import numpy as np

from face_retarget.face.robot import RobotDescription
from face_retarget.face.sim import make_virtual_face
from face_retarget.testing.observer import TopicRecorder, ros_context, wait_for_subscribers

OBSERVED = 'blendshapes/observed'


def wait_face_follows(domain_id: int, robot: RobotDescription, timeout: float = 30.0,
                      tolerance: float = 0.06) -> None:
    """AssertionError unless the face reads a far command, then rest, within `tolerance`."""
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, to_msg

    face = make_virtual_face(robot, seed=0)  # the virtual_face node's default seed
    with ros_context(domain_id) as (node, executor):
        rec = TopicRecorder(node, executor, sensor=[OBSERVED])
        direct = node.create_publisher(Float32MultiArray, 'commands/direct', COMMAND_QOS)
        assert wait_for_subscribers(direct, timeout, executor), 'no driver on commands/direct'
        assert rec.wait_for_publishers(timeout), 'no virtual face on blendshapes/observed'
        for command in (robot.make_safe(robot.upper), robot.rest):
            expected = face.expected(command[None])[0]
            direct.publish(to_msg(command, 'actuators'))
            assert rec.wait_for(OBSERVED, start=rec.count(OBSERVED), timeout=timeout,
                                predicate=lambda v, e=expected: np.abs(v - e).max() < tolerance), \
                f'the face does not follow commands/direct to {command.tolist()}'
