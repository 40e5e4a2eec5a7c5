"""`virtual_face`: commands/applied -> blendshapes/observed, the simulated Nikola + camera.

The core `VirtualFace` read by a simulated ARKit camera at `camera_rate` frames per second
(default: the sim parameters' camera), so the whole graph runs without hardware. With
`dynamics` (the default) the face moves in real time: each applied command starts the
actuators moving (transport delay, lag, rate limits, skin play: `face.dynamics`), and each
frame shows the face as it was `camera_delay_frames` earlier, as a real camera would. Without,
every frame shows the settled reading of the newest command. Commands that would tear the
skin (or leave a range) are refused with a warning, the last safe ones kept: anyone on the
domain can publish commands/applied, and a face must not take them. `camera_rate` takes
effect when set at run time; the face (`robot`, `sim_parameters`, `seed`, `dynamics`) is
read-only.
"""

from __future__ import annotations

import sys
import time

import numpy as np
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
    declare,
    run_node,
    safe_commands,
    to_msg,
)


class VirtualFaceNode(Node):
    """commands/applied -> blendshapes/observed: the simulated face and its camera."""

    def __init__(self) -> None:
        super().__init__('virtual_face')
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)")
        sim_params = declare(self, 'sim_parameters', '',
                             'virtual face YAML (default: <robot>_sim.yaml beside the robot)')
        seed = declare(self, 'seed', 0, 'camera noise seed', lo=0, hi=2**31 - 1, integer=True)
        rate = declare(self, 'camera_rate', 0.0,
                       "camera frames per second (0: the sim parameters' camera)", lo=0.0,
                       hi=1000.0, on_set=self._set_camera_rate)
        self.moving = declare(self, 'dynamics', True,
                              'move in real time (false: every frame shows the settled face)')
        try:
            self.robot = load_robot(robot_path or None)
            self.face = make_virtual_face(self.robot, seed=seed, params_path=sim_params or None)
        except (RobotDescriptionError, SimParameterError) as exc:
            raise StartupError(str(exc)) from None
        rate = rate or self.face.camera_rate
        # A frame shows the face camera_delay frames before it is delivered (the sim's camera).
        self.latency = self.face.dynamics.camera_latency if self.moving else 0.0
        self.warnings = ThrottledWarnings(self)
        self.commands = self.robot.rest.copy()
        self.publisher = self.create_publisher(Float32MultiArray, 'blendshapes/observed', SENSOR_QOS)
        self.create_subscription(Float32MultiArray, 'commands/applied', self._on_applied, COMMAND_QOS)
        self._camera = self.create_timer(1.0 / rate, self._on_camera)

    def _set_camera_rate(self, rate: float) -> None:
        self._camera.timer_period_ns = round(1e9 / (rate or self.face.camera_rate))
        self._camera.reset()

    def _on_applied(self, msg: Float32MultiArray) -> None:
        commands = safe_commands(msg, self.robot, 'commands/applied', self.warnings,
                                 'refused, keeping the last safe commands')
        if commands is None:
            return
        self.commands = commands
        if self.moving:
            self.face.apply_at(time.monotonic(), commands)

    def _on_camera(self) -> None:
        if self.moving:
            reading = self.face.capture(time.monotonic() - self.latency)
        else:
            reading = self.face.observe(np.asarray(self.commands)[None, :])[0]
        self.publisher.publish(to_msg(reading, BLENDSHAPES))


def main(args: list[str] | None = None) -> int:
    """The `virtual_face` executable: run the node until SIGINT."""
    return run_node(VirtualFaceNode, 'virtual_face', args)


if __name__ == '__main__':
    sys.exit(main())
