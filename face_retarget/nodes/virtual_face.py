"""`virtual_face`: commands/applied -> blendshapes/observed, the simulated Nikola + camera.

The core `VirtualFace` read by a simulated ARKit camera at `camera_rate` frames per second
(default: the sim parameters' camera), so the whole graph runs without hardware. With
`dynamics` (the default) the face moves in real time: each applied command starts the
actuators moving (transport delay, lag, rate limits, skin play: `face.dynamics`), and each
frame shows the face as it was `camera_delay_frames` earlier, as a real camera would. Without,
every frame shows the settled reading of the newest command. Rows that would tear the skin are
counted and warned about.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.face.sim import SimParameterError, make_virtual_face
from face_retarget.nodes.common import (
    BLENDSHAPES,
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    create_or_exit,
    declare,
    from_msg,
    to_msg,
)


class VirtualFaceNode(Node):
    def __init__(self) -> None:
        super().__init__('virtual_face')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)",
                             read_only=True)
        sim_params = declare(self, 'sim_parameters', '',
                             'virtual face YAML (default: <robot>_sim.yaml beside the robot)',
                             read_only=True)
        seed = declare(self, 'seed', 0, 'camera noise seed', lo=0, hi=2**31 - 1, integer=True,
                       read_only=True)
        rate = declare(self, 'camera_rate', 0.0,
                       "camera frames per second (0: the sim parameters' camera)", lo=0.0, hi=1000.0,
                       read_only=True)
        self.moving = declare(self, 'dynamics', True,
                              'move in real time (false: every frame shows the settled face)',
                              read_only=True)
        try:
            self.robot = load_robot(robot_path or None)
            self.face = make_virtual_face(self.robot, seed=seed, params_path=sim_params or None)
        except (RobotDescriptionError, SimParameterError) as exc:
            raise StartupError(str(exc)) from None
        rate = rate or self.face.camera_rate
        self.latency = self.face.dynamics.camera_delay / rate if self.moving else 0.0
        self.warnings = ThrottledWarnings(self)
        self.commands = self.robot.rest.copy()
        self.publisher = self.create_publisher(Float32MultiArray, 'blendshapes/observed', SENSOR_QOS)
        self.create_subscription(Float32MultiArray, 'commands/applied', self._on_applied, COMMAND_QOS)
        self.create_timer(1.0 / rate, self._on_camera)

    def _on_applied(self, msg: Float32MultiArray) -> None:
        try:
            commands = from_msg(msg, self.robot.num_actuators, 'commands/applied')
        except ValueError as exc:
            self.warnings.warn('bad_commands', f'dropped commands: {exc}')
            return
        if self.robot.violations(commands).any():
            self.warnings.warn('tear', 'applied commands break a range or the skin rule: '
                               'a real face would tear')
        self.commands = commands
        if self.moving:
            self.face.apply_at(time.monotonic(), commands)

    def _on_camera(self) -> None:
        if self.moving:
            reading = self.face.capture(time.monotonic() - self.latency)
        else:
            reading = self.face.observe(np.asarray(self.commands)[None, :])[0]
        self.publisher.publish(to_msg(reading, BLENDSHAPES))


def main(args=None) -> int:
    rclpy.init(args=args)
    node = create_or_exit(VirtualFaceNode, 'virtual_face')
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
