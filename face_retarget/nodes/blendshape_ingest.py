"""`blendshape_ingest`: frames from phones (TCP JSON or Live Link UDP) -> blendshapes/raw.

The sockets are `live.phone_servers.TcpJsonServer` and `live.livelink_udp`: they validate
every frame before this node publishes it, answer tcp_json frames with the safe commands this
node passes on from commands/safe (only those that are safe for `robot`: anyone on the domain
can publish there), and report refusals, which this node turns into
rate-limited warnings naming the client and the reason. The limits (`allowed_clients`,
`max_frame_bytes`, `answer_wait`, `max_clients`, the three timeouts) take effect when set at run
time; `protocol`, `host` and `port` are read-only (the socket is bound once).

An optional shared token (tcp_json; `live.tokens`) comes from the `token` parameter, the file
named by `token_file` or the environment variable FACE_RETARGET_TOKEN. It is never logged, and
the `token` parameter is undeclared once read, so the parameter services do not hand it out.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.live.ingest import MAX_FRAME_BYTES, ClientFilter
from face_retarget.live.listening import ListenError
from face_retarget.live.livelink_udp import LiveLinkUdpReceiver
from face_retarget.live.phone_servers import ServerLimits, TcpJsonServer
from face_retarget.live.tokens import TokenError, load_token
from face_retarget.nodes.common import (
    BLENDSHAPES,
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    declare,
    describe,
    run_node,
    safe_commands,
    setter,
    to_msg,
)

PROTOCOLS = ('tcp_json', 'livelink_udp')


class BlendshapeIngestNode(Node):
    """Phone frames from a socket -> blendshapes/raw; tcp_json frames answered with commands/safe."""

    def __init__(self) -> None:
        super().__init__('blendshape_ingest')
        self.protocol = declare(self, 'protocol', 'tcp_json', f'wire format: one of {PROTOCOLS}')
        if self.protocol not in PROTOCOLS:
            raise StartupError(f'protocol {self.protocol!r} is not one of {PROTOCOLS}')
        host = declare(self, 'host', '127.0.0.1', 'address to listen on (0.0.0.0: all interfaces)')
        default_port = 11111 if self.protocol == 'livelink_udp' else 5005
        port = declare(self, 'port', default_port, 'port to listen on (0: any free port)',
                       lo=0, hi=65535, integer=True)
        allowed = declare(self, 'allowed_clients', [''],
                          'IP addresses or CIDR networks allowed to send; empty: everyone',
                          on_set=self._set_allowed, check=ClientFilter)
        limits = self.limits = ServerLimits()
        limits.max_frame_bytes = declare(
            self, 'max_frame_bytes', MAX_FRAME_BYTES, 'largest accepted frame in bytes',
            lo=256, hi=1 << 20, integer=True, on_set=setter(limits, 'max_frame_bytes'))
        limits.answer_wait = declare(
            self, 'answer_wait', limits.answer_wait,
            'tcp_json: seconds to wait for the commands of a frame', lo=0.0, hi=1.0,
            on_set=setter(limits, 'answer_wait'))
        limits.max_clients = declare(
            self, 'max_clients', limits.max_clients, 'tcp_json: simultaneous connections',
            lo=1, hi=64, integer=True, on_set=setter(limits, 'max_clients'))
        limits.client_timeout = declare(
            self, 'client_timeout', limits.client_timeout,
            'tcp_json: seconds a client may go without completing a line before it is dropped',
            lo=0.1, hi=3600.0, on_set=setter(limits, 'client_timeout'))
        limits.first_frame_timeout = declare(
            self, 'first_frame_timeout', limits.first_frame_timeout,
            'tcp_json: seconds a new connection has for its first valid frame', lo=0.1,
            hi=3600.0, on_set=setter(limits, 'first_frame_timeout'))
        limits.partial_line_timeout = declare(
            self, 'partial_line_timeout', limits.partial_line_timeout,
            'tcp_json: seconds to finish a line once it has begun', lo=0.1, hi=3600.0,
            on_set=setter(limits, 'partial_line_timeout'))
        robot_path = declare(self, 'robot', '', 'robot description YAML, to check the commands '
                             "answered (default: package's nikola)")
        try:
            self.robot = load_robot(robot_path or None)
        except RobotDescriptionError as exc:
            raise StartupError(str(exc)) from None
        token = self._token()
        self.warnings = ThrottledWarnings(self)
        self.publisher = self.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        self.server: TcpJsonServer | LiveLinkUdpReceiver
        try:
            if self.protocol == 'tcp_json':
                self.server = TcpJsonServer(host, port, self._publish, self.warnings.warn,
                                            limits=limits, allowed=ClientFilter(allowed),
                                            token=token)
            else:
                self.server = LiveLinkUdpReceiver(host, port, self._publish, self.warnings.warn,
                                                  allowed=ClientFilter(allowed))
        except ListenError as exc:
            raise StartupError(str(exc)) from None
        self.port = self.server.port
        self.create_subscription(Float32MultiArray, 'commands/safe', self._on_commands, COMMAND_QOS)
        self.get_logger().info(f'listening for {self.protocol} on {host}:{self.port}'
                               + (', token required' if token is not None else ''))

    def _token(self) -> bytes | None:
        """The tcp_json token, if one is configured; StartupError if it is unusable."""
        # Any type, so that an unquoted numeric token is refused by this check, never by
        # rclpy's type error (which would print the value); undeclared once read, so
        # `ros2 param get` cannot read it off the graph.
        desc = describe('tcp_json: shared token the first frame of every connection must carry '
                        '(prefer token_file or FACE_RETARGET_TOKEN: a parameter can be read on '
                        'the command line)')
        desc.dynamic_typing = True
        value = self.declare_parameter('token', '', desc).value
        self.undeclare_parameter('token')
        if not isinstance(value, str):
            raise StartupError(f'the token parameter is a {type(value).__name__}, not a string '
                               '(quote it)')
        file = declare(self, 'token_file', '', 'tcp_json: file holding the shared token')
        try:
            token = load_token(value, file)
        except TokenError as exc:
            raise StartupError(str(exc)) from None
        if token is not None and self.protocol != 'tcp_json':
            raise StartupError('a token is only checked by tcp_json; livelink_udp cannot carry '
                               'one (restrict it with allowed_clients and a firewall)')
        return token

    def _set_allowed(self, allowed: list[str]) -> None:
        self.server.allowed = ClientFilter(allowed)

    def _on_commands(self, msg: Float32MultiArray) -> None:
        if not isinstance(self.server, TcpJsonServer):  # Live Link is not answered
            return
        commands = safe_commands(msg, self.robot, 'commands/safe', self.warnings,
                                 'not answering the phone with these commands')
        if commands is not None:
            self.server.update_commands(commands.tolist())

    def _publish(self, blendshapes: np.ndarray) -> bool:
        """Publish one validated frame (from a server thread); False while shutting down."""
        try:
            self.publisher.publish(to_msg(blendshapes, BLENDSHAPES))
        except Exception:
            if self.context.ok():
                raise
            return False  # SIGINT shut the context down under a client thread: stopping
        return True

    def destroy_node(self) -> None:
        """Close the socket and its threads, then stop."""
        self.server.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """The `blendshape_ingest` executable: run the node until SIGINT."""
    return run_node(BlendshapeIngestNode, 'blendshape_ingest', args)


if __name__ == '__main__':
    sys.exit(main())
