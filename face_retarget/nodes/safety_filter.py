"""`safety_filter`: commands/solved -> commands/safe, the last line of defence for the skin.

It trusts nothing; the logic is `live.safety.SkinSafetyFilter`: wrong sizes and NaN/inf are
dropped with a warning (nothing published); everything else is rounded, clipped to the actuator
ranges and put through the skin constraint. With `max_step` > 0 each actuator moves at most
that much per message; the rate-limited vector is made safe again, because stepping from one
safe command toward another can pass through states with both sides of a pair active.
`max_step` takes effect when set at run time; `robot` is read-only.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.live.safety import SkinSafetyFilter, UnsafeCommandError, UnsafeInputError
from face_retarget.nodes.common import (
    ACTUATORS,
    COMMAND_QOS,
    StartupError,
    ThrottledWarnings,
    declare,
    run_node,
    to_msg,
)


class SafetyFilterNode(Node):
    """commands/solved -> commands/safe: validated, clipped, the skin constraint applied."""

    def __init__(self) -> None:
        super().__init__('safety_filter')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)")
        max_step = declare(self, 'max_step', 0.0,
                           'largest change per actuator per message, actuator units (0: off)',
                           lo=0.0, hi=100000.0, on_set=self._set_max_step)
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        self.safety = SkinSafetyFilter(self.robot, max_step)
        self.warnings = ThrottledWarnings(self)
        self.publisher = self.create_publisher(Float32MultiArray, 'commands/safe', COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'commands/solved', self._on_solved, COMMAND_QOS)

    def _set_max_step(self, value: float) -> None:
        self.safety.max_step = value  # from the next message on

    def _on_solved(self, msg: Float32MultiArray) -> None:
        try:
            commands = self.safety.validate(msg.data, 'commands/solved')
            safe = self.safety.filter(commands, 'commands/solved')
        except UnsafeInputError as exc:
            self.warnings.warn('bad_commands', f'dropped commands: {exc}')
            return
        except UnsafeCommandError as exc:  # cannot happen unless make_safe is broken: send nothing
            self.get_logger().error(str(exc))
            return
        if self.robot.violations(commands).any():
            self.warnings.warn('unsafe_input', 'input broke a range or the skin rule; corrected')
        self.publisher.publish(to_msg(safe, ACTUATORS))


def main(args: list[str] | None = None) -> int:
    """The `safety_filter` executable: run the node until SIGINT."""
    return run_node(SafetyFilterNode, 'safety_filter', args)


if __name__ == '__main__':
    sys.exit(main())
