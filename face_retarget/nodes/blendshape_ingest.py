"""`blendshape_ingest`: frames from phones (TCP JSON or Live Link UDP) -> blendshapes/raw.

Sockets are served by background threads (one per TCP client), so a slow or hostile client
never stalls the executor or the other clients. Every frame is validated by
`core.ingest` before anything is published; a refused frame gets a rate-limited warning that
says why (and, over TCP, an answer line with the error).

tcp_json answers: each frame is answered, in order, with the first commands/safe message that
arrives after it was published: in the paper's paced loop (the app sends its next frame only
once answered) that is the answer computed for this very frame. If none comes within
`answer_wait`, the latest commands seen are sent; before any commands ever arrived (calibration
pending) it answers at once with null and a "note", since nothing is being solved yet. Reading
never waits for answers (a second thread per connection sends them), so a client streaming at
60 Hz builds no backlog.

Limits against hostile clients (all parameters): `max_frame_bytes` per line (a longer one is
refused and skipped, never buffered), `max_clients` simultaneous TCP connections (more are
closed at once), and `client_timeout`: a TCP client that completes no line for that long (a
slow client that never finishes one, or an idle one) is disconnected, so such clients cannot
hold every slot.
"""

from __future__ import annotations

import collections
import json
import math
import socket
import sys
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget.live.ingest import (
    MAX_FRAME_BYTES,
    ClientFilter,
    IngestError,
    LineSplitter,
    decode_json_frame,
    decode_livelink_datagram,
    encode_answer,
)
from face_retarget.nodes.common import (
    BLENDSHAPES,
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    create_or_exit,
    declare,
    to_msg,
)

PROTOCOLS = ('tcp_json', 'livelink_udp')
_POLL = 0.2  # seconds: how often blocking socket calls look up to see if we are stopping
MAX_PENDING_ANSWERS = 256  # tcp_json frames read but not yet answered, per connection


class BlendshapeIngestNode(Node):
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
                          'IP addresses or CIDR networks allowed to send; empty: everyone')
        self.max_bytes = declare(self, 'max_frame_bytes', MAX_FRAME_BYTES,
                                 'largest accepted frame in bytes', lo=256, hi=1 << 20, integer=True)
        self.answer_wait = declare(self, 'answer_wait', 0.05,
                                   'tcp_json: seconds to wait for the commands of a frame',
                                   lo=0.0, hi=1.0)
        self.max_clients = declare(self, 'max_clients', 8, 'tcp_json: simultaneous connections',
                                   lo=1, hi=64, integer=True)
        self.client_timeout = declare(
            self, 'client_timeout', 5.0,
            'tcp_json: seconds a client may go without completing a line before it is dropped',
            lo=0.1, hi=3600.0)
        self.client_filter = ClientFilter(allowed)
        self.warnings = ThrottledWarnings(self)
        self.publisher = self.create_publisher(Float32MultiArray, 'blendshapes/raw', SENSOR_QOS)
        # Answers carry the latest safe commands; `_seq` counts them so a connection can wait
        # for the first one newer than its frame.
        self._commands_lock = threading.Condition()
        self._commands: list[float] | None = None
        self._seq = 0
        self.create_subscription(Float32MultiArray, 'commands/safe', self._on_commands, COMMAND_QOS)
        self.accepted = 0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        # Open tcp_json connections (not `_clients`: rclpy.Node uses that name). A slot is
        # given back before its socket closes, so a client that has seen the close can
        # reconnect at once (counting live threads raced with that).
        self._open_connections: dict[str, float] = {}  # client -> connected at (monotonic)
        self._connections_lock = threading.Lock()
        kind = socket.SOCK_STREAM if self.protocol == 'tcp_json' else socket.SOCK_DGRAM
        self.sock = socket.socket(socket.AF_INET6 if ':' in host else socket.AF_INET, kind)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise StartupError(f'cannot listen on {host}:{port}: {exc.strerror or exc}') from None
        self.sock.settimeout(_POLL)
        self.port = self.sock.getsockname()[1]
        if self.protocol == 'tcp_json':
            # The system's default backlog, not max_clients: a client over the limit is then
            # accepted and closed at once instead of waiting in SYN retries (a second or more).
            self.sock.listen()
            self._spawn(self._accept_loop)
        else:
            self._spawn(self._udp_loop)
        self.get_logger().info(f'listening for {self.protocol} on {host}:{self.port}')

    def _spawn(self, target, *args) -> threading.Thread:
        thread = threading.Thread(target=target, args=args, daemon=True)
        thread.start()
        self._threads = [t for t in self._threads if t.is_alive()] + [thread]
        return thread

    # ---- commands for the answers -------------------------------------------------------
    def _on_commands(self, msg: Float32MultiArray) -> None:
        with self._commands_lock:
            self._commands = list(msg.data)
            self._seq += 1
            self._commands_lock.notify_all()

    def _answer_if_ready(self, entry: tuple) -> bytes | None:
        """The answer line of a pending frame once it can be given, else None (call locked).

        Ready when commands arrived after the frame was published, when its `answer_wait` ran
        out (the latest commands then), or at once when no commands ever arrived (calibration
        pending: nothing is being solved, so nothing will come).
        """
        t, seq_before, deadline, ready = entry
        if ready is not None:
            return ready
        if self._commands is None:
            return encode_answer(t, None, note='frame accepted; no safe commands yet')
        if self._seq != seq_before or time.monotonic() >= deadline:
            return encode_answer(t, self._commands)
        return None

    # ---- publishing ---------------------------------------------------------------------
    def _publish(self, blendshapes) -> int | None:
        with self._commands_lock:
            seq = self._seq
        try:
            self.publisher.publish(to_msg(blendshapes, BLENDSHAPES))
        except Exception:
            if self.context.ok():
                raise
            return None  # SIGINT shut the context down under a client thread: stopping
        self.accepted += 1
        return seq

    def _refuse(self, client: str, exc: IngestError) -> None:
        self.warnings.warn(exc.reason, f'dropped frame from {client}: {exc}')

    # ---- tcp_json -----------------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, addr = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # socket closed: shutting down
            client = f'{addr[0]}:{addr[1]}'
            if not self.client_filter.allows(addr[0]):
                self.warnings.warn('not_allowed', f'refused connection from {client}: '
                                   'not in allowed_clients')
                conn.close()
                continue
            with self._connections_lock:
                now = time.monotonic()
                held = {c: now - t for c, t in self._open_connections.items()}
                if len(held) < self.max_clients:
                    self._open_connections[client] = now
            if len(held) >= self.max_clients:
                self.warnings.warn('too_many_clients', f'refused {client}: max_clients '
                                   f'({self.max_clients}) connections open: ' + ', '.join(
                                       f'{c} for {age:.1f} s' for c, age in held.items()))
                conn.close()
                continue
            self._spawn(self._serve_client, conn, client)

    def _serve_client(self, conn: socket.socket, client: str) -> None:
        """Read frames and publish them as they come; a second thread answers them in order.

        Reading never waits for an answer, so a client streaming at 60 Hz is not held back by
        the solver: each frame is answered by the first commands that follow it (or, after
        `answer_wait`, the latest ones), and the pending queue is bounded (back-pressure).
        """
        splitter = LineSplitter(self.max_bytes)
        conn.settimeout(_POLL)
        pending: collections.deque = collections.deque()
        done = threading.Event()
        answerer = threading.Thread(target=self._answer_loop, args=(conn, pending, done),
                                    daemon=True)
        answerer.start()
        last_line = time.monotonic()  # a trickle of bytes without a newline does not count
        try:
            while not self._stop.is_set() and answerer.is_alive():
                if time.monotonic() - last_line > self.client_timeout:
                    self.warnings.warn('client_timeout', f'dropped {client}: no complete line for '
                                       f'{self.client_timeout:g} s')
                    return
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not data:
                    return  # client closed
                items = splitter.feed(data)
                if items:
                    last_line = time.monotonic()
                for item in items:
                    if isinstance(item, IngestError):
                        self._refuse(client, item)
                        entry = (None, 0, 0.0, encode_answer(None, None, error=str(item)))
                    else:
                        entry = self._handle_line(item, client)
                    with self._commands_lock:
                        while len(pending) >= MAX_PENDING_ANSWERS and not self._stop.is_set():
                            self._commands_lock.wait(_POLL)
                        pending.append(entry)
                        self._commands_lock.notify_all()
        finally:
            done.set()
            with self._commands_lock:
                self._commands_lock.notify_all()
            answerer.join(timeout=2 * _POLL + self.answer_wait)
            with self._connections_lock:
                self._open_connections.pop(client, None)
            conn.close()

    def _answer_loop(self, conn: socket.socket, pending: collections.deque,
                     done: threading.Event) -> None:
        while True:
            with self._commands_lock:
                while True:
                    if self._stop.is_set() or (done.is_set() and not pending):
                        return
                    answer = self._answer_if_ready(pending[0]) if pending else None
                    if answer is not None:
                        pending.popleft()
                        self._commands_lock.notify_all()  # room for the reader
                        break
                    wait = pending[0][2] - time.monotonic() if pending else _POLL
                    self._commands_lock.wait(max(1e-3, min(wait, _POLL)))
            try:
                conn.sendall(answer)
            except OSError:
                return

    def _handle_line(self, line: bytes, client: str) -> tuple:
        """Decode and publish one line; the pending-answer entry (t, seq, deadline, ready)."""
        try:
            frame = decode_json_frame(line, self.max_bytes)
        except IngestError as exc:
            self._refuse(client, exc)
            return (None, 0, 0.0, encode_answer(_frame_time(line), None, error=str(exc)))
        seq = self._publish(frame.blendshapes)
        if seq is None:
            return (frame.t, 0, 0.0, encode_answer(frame.t, None, error='ingest is shutting down'))
        return (frame.t, seq, time.monotonic() + self.answer_wait, None)

    # ---- livelink_udp -------------------------------------------------------------------
    def _udp_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            client = f'{addr[0]}:{addr[1]}'
            try:
                self.client_filter.check(addr[0])
                frame = decode_livelink_datagram(data)
            except IngestError as exc:
                self._refuse(client, exc)
                continue
            if frame is not None:
                self._publish(frame.blendshapes)

    def destroy_node(self) -> None:
        self._stop.set()
        with self._commands_lock:
            self._commands_lock.notify_all()
        self.sock.close()
        for thread in self._threads:
            thread.join(timeout=2 * _POLL + self.answer_wait)
        super().destroy_node()


def _frame_time(line: bytes) -> float | None:
    """The "t" of a refused frame, if it has a readable one (so the client can match it)."""
    try:
        t = json.loads(line).get('t')
    except (ValueError, AttributeError, RecursionError):
        return None
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        return None
    return float(t)


def main(args=None) -> int:
    rclpy.init(args=args)
    node = create_or_exit(BlendshapeIngestNode, 'blendshape_ingest')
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
