"""`face_view`: the person and the robot as faces, live, in a browser.

Subscribes to `blendshapes/target` (the person, already calibrated), `blendshapes/observed`
(the robot's raw reading) and `commands/applied` (to know when the robot rests) and serves one
page at http://host:port/ with its WebSocket at /ws (`face_retarget.view.server`): both faces
drawn by `face_retarget.view`, the shapes that differ most, and the response time (the lag that
best aligns the robot's calibrated reading with the target over the last `window` seconds).

The robot's reading is calibrated with the robot default: from `model` (the model file's
robot default, what the surrogate learnt) when given, else measured here as the mean of the
first `rest_frames` observed frames after commands/applied has held the robot's rest pose for
its settle time; until then the page shows the raw reading and says so.

The ROS callbacks only decode and store the newest frames; the server thread draws and sends
at `refresh_rate`, only the newest frame, so a slow browser never holds up the node. A
malformed message is dropped with a rate-limited warning and the page keeps the last good face.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import RobotDescription, RobotDescriptionError, load_robot
from face_retarget.nodes.common import (
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    blendshapes_from_msg,
    declare,
    from_msg,
    run_node,
)
from face_retarget.view.comparison import LiveComparison
from face_retarget.view.page import frame_message, page_html
from face_retarget.view.server import FaceViewServer


def _model_default(path: str, robot: RobotDescription) -> np.ndarray:
    from face_retarget.method.model import ModelFileError, load_model

    try:
        return load_model(path, robot=robot).robot_default
    except ModelFileError as exc:
        raise StartupError(str(exc)) from None


class FaceViewNode(Node):
    """blendshapes/target and blendshapes/observed -> a live web page of both faces."""

    def __init__(self) -> None:
        super().__init__('face_view')
        host = declare(self, 'host', '127.0.0.1', 'address to serve the page on (loopback only '
                       'by default; 0.0.0.0 for every interface)')
        port = declare(self, 'port', 8080, 'TCP port of the page (0: any free port, logged)',
                       lo=0, hi=65535, integer=True)
        max_clients = declare(self, 'max_clients', 4, 'browsers served at once; more get 503',
                              lo=1, hi=64, integer=True)
        rate = declare(self, 'refresh_rate', 20.0, 'page updates per second at most', lo=1.0,
                       hi=60.0)
        window = declare(self, 'window', 5.0, 'seconds of history for the response time',
                         lo=1.0, hi=60.0)
        robot_path = declare(self, 'robot', '', "robot description YAML (default: package's nikola)")
        model = declare(self, 'model', '', 'model file whose robot default calibrates the '
                        "robot's reading (default: measured at rest)")
        rest_frames = declare(self, 'rest_frames', 10, 'observed frames at rest that make the '
                              'measured robot default', lo=1, hi=1000, integer=True)
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        default = _model_default(model, self.robot) if model else None
        self.live = LiveComparison(
            shapes=self.robot.blendshape_indices.tolist(), robot_default=default,
            default_source=f'from the model file {model}', robot_rest=self.robot.rest,
            settle_time=self.robot.settle_time, rest_frames=rest_frames, window=window)
        self.warnings = ThrottledWarnings(self)
        self.server = FaceViewServer(
            host, port, page=page_html(max_clients=max_clients), frame_source=self._frame,
            max_clients=max_clients, refresh_rate=rate,
            on_error=lambda text: self.warnings.warn('draw', text))
        bound = self.server.start()     # OSError (address in use): one line, exit 1
        self.create_subscription(Float32MultiArray, 'blendshapes/target', self._on_target, SENSOR_QOS)
        self.create_subscription(Float32MultiArray, 'blendshapes/observed', self._on_observed,
                                 SENSOR_QOS)
        self.create_subscription(Float32MultiArray, 'commands/applied', self._on_applied, COMMAND_QOS)
        shown = f'[{host}]' if ':' in host else host
        self.get_logger().info(f'open http://{shown}:{bound}/ in a browser (at most {max_clients} '
                               'at once)')

    def _frame(self) -> tuple[int, str]:
        snapshot = self.live.snapshot()
        return snapshot.version, frame_message(snapshot)

    def _on_target(self, msg: Float32MultiArray) -> None:
        try:
            values = blendshapes_from_msg(msg, 'blendshapes/target')
        except ValueError as exc:
            self.live.refuse('target')
            self.warnings.warn('bad_target', f'dropped a frame, keeping the last good face: {exc}')
            return
        self.live.add_target(values, time.monotonic())

    def _on_observed(self, msg: Float32MultiArray) -> None:
        try:
            values = blendshapes_from_msg(msg, 'blendshapes/observed')
        except ValueError as exc:
            self.live.refuse('observed')
            self.warnings.warn('bad_observed', f'dropped a frame, keeping the last good face: {exc}')
            return
        self.live.add_observed(values, time.monotonic())

    def _on_applied(self, msg: Float32MultiArray) -> None:
        try:
            commands = from_msg(msg, self.robot.num_actuators, 'commands/applied')
        except ValueError as exc:
            self.warnings.warn('bad_commands', f'ignored applied commands: {exc}')
            return
        self.live.add_applied(commands, time.monotonic())

    def destroy_node(self) -> None:
        """Stop the web server, then the node."""
        self.server.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """The `face_view` executable: run the node until SIGINT."""
    return run_node(FaceViewNode, 'face_view', args)


if __name__ == '__main__':
    sys.exit(main())
