"""`blendshape_ingest`: frames from phones (TCP JSON or Live Link UDP) -> blendshapes/raw.

The sockets are `live.phone_servers` (`TcpJsonServer`, `LiveLinkUdpReceiver`): they validate
every frame before this node publishes it, answer tcp_json frames with the safe commands this
node passes on from commands/safe, and report refusals, which this node turns into
rate-limited warnings naming the client and the reason. The limits (`allowed_clients`,
`max_frame_bytes`, `answer_wait`, `max_clients`, `client_timeout`) take effect when set at run
time; `protocol`, `host` and `port` are read-only (the socket is bound once).
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.live.ingest import MAX_FRAME_BYTES, ClientFilter
from face_retarget.live.phone_servers import (
    ListenError,
    LiveLinkUdpReceiver,
    ServerLimits,
    TcpJsonServer,
)
from face_retarget.nodes.common import (
    BLENDSHAPES,
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    declare,
    run_node,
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
        self.warnings = ThrottledWarnings(self)
        self.publisher = self.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        self.server: TcpJsonServer | LiveLinkUdpReceiver
        try:
            if self.protocol == 'tcp_json':
                self.server = TcpJsonServer(host, port, self._publish, self.warnings.warn,
                                            limits=limits, allowed=ClientFilter(allowed))
            else:
                self.server = LiveLinkUdpReceiver(host, port, self._publish, self.warnings.warn,
                                                  allowed=ClientFilter(allowed))
        except ListenError as exc:
            raise StartupError(str(exc)) from None
        self.port = self.server.port
        self.create_subscription(Float32MultiArray, 'commands/safe', self._on_commands, COMMAND_QOS)
        self.get_logger().info(f'listening for {self.protocol} on {host}:{self.port}')

    def _set_allowed(self, allowed: list[str]) -> None:
        self.server.allowed = ClientFilter(allowed)

    def _on_commands(self, msg: Float32MultiArray) -> None:
        if isinstance(self.server, TcpJsonServer):  # Live Link is not answered
            self.server.update_commands(msg.data)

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
