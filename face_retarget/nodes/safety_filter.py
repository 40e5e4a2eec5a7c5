"""`safety_filter`: commands/solved -> commands/safe, the last line of defence for the skin.

It trusts nothing: wrong sizes and NaN/inf are dropped with a warning; everything else is
rounded, clipped to the actuator ranges and put through the skin constraint
(`RobotDescription.make_safe`). With `max_step` > 0 each actuator moves at most that much per
message; the rate-limited vector is made safe again, because stepping from one safe command
toward another can pass through states with both sides of a pair active.
"""

from __future__ import annotations

import sys

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.core.robot import RobotDescriptionError, load_robot
from face_retarget.core.smoothing import rate_limit
from face_retarget.nodes.common import (
    ACTUATORS,
    COMMAND_QOS,
    StartupError,
    ThrottledWarnings,
    create_or_exit,
    declare,
    from_msg,
    to_msg,
)


class SafetyFilterNode(Node):
    def __init__(self) -> None:
        super().__init__('safety_filter')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)",
                             read_only=True)
        self.max_step = declare(self, 'max_step', 0.0,
                                'largest change per actuator per message, actuator units (0: off)',
                                lo=0.0, hi=100000.0)
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        self.warnings = ThrottledWarnings(self)
        self._last: np.ndarray | None = None
        self.publisher = self.create_publisher(Float32MultiArray, 'commands/safe', COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'commands/solved', self._on_solved, COMMAND_QOS)

    def filter(self, commands: np.ndarray) -> np.ndarray:
        safe = self.robot.make_safe(commands)
        if self.max_step > 0 and self._last is not None:
            safe = self.robot.make_safe(rate_limit(self._last, safe, self.max_step))
        self._last = safe
        return safe

    def _on_solved(self, msg: Float32MultiArray) -> None:
        try:
            commands = from_msg(msg, self.robot.num_actuators, 'commands/solved')
        except ValueError as exc:
            self.warnings.warn('bad_commands', f'dropped commands: {exc}')
            return
        safe = self.filter(commands)
        if self.robot.violations(commands).any():
            self.warnings.warn('unsafe_input', 'input broke a range or the skin rule; corrected')
        self.publisher.publish(to_msg(safe, ACTUATORS))


def main(args=None) -> int:
    rclpy.init(args=args)
    node = create_or_exit(SafetyFilterNode, 'safety_filter')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
