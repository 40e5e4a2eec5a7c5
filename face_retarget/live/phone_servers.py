"""The tcp_json server phones send frames to, without ROS (`blendshape_ingest` runs it; the
Live Link UDP receiver is `live.livelink_udp`).

It validates every frame with `live.ingest` before handing it to a `publish` callback, and
reports every refusal to a `warn(reason, text)` callback (the node rate-limits it). Each
client is served by background threads of its own, so a slow or hostile client never stalls
the caller or the other clients.

tcp_json answers: each frame is answered, in order, with the first commands that arrive (via
`update_commands`) after it was published: in the paper's paced loop (the app sends its next
frame only once answered) that is the answer computed for this very frame. If none come within
`answer_wait`, the latest commands are sent; before any commands ever arrived (calibration
pending) it answers at once with null and a note, since nothing is being solved yet. Reading
never waits for answers (a second thread per connection sends them), so a client streaming at
60 Hz builds no backlog; at most `max_pending` frames per connection wait for an answer, then
reading pauses (TCP back-pressure).

Limits against hostile clients (`ServerLimits`, changeable while the server runs):
`max_frame_bytes` per line (a longer one is refused and skipped, never buffered);
`max_clients` simultaneous connections: when all are taken, a new client takes the slot of the
connection longest without a valid frame, never a streaming one (`live.connection_slots`;
when every slot streams the new client is closed at once); and three deadlines, so that
half-open or silent connections cannot hold slots (slow loris): `first_frame_timeout` for a
connection's first valid frame, `partial_line_timeout` for finishing a line once begun, and
`client_timeout` without completing any line. `allowed` filters clients by address (a client
not allowed is closed at once, unanswered); with a `token` (`live.tokens`) the first frame of
every connection must carry it, else it is answered with an error and closed.
"""

from __future__ import annotations

import collections
import json
import math
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

from face_retarget.live.connection_slots import Connection, ConnectionSlots
from face_retarget.live.ingest import (
    MAX_FRAME_BYTES,
    ClientFilter,
    IngestError,
    LineSplitter,
    decode_json_frame,
    encode_answer,
)
from face_retarget.live.listening import (
    POLL,
    DaemonThreads,
    Publish,
    Warn,
    listening_socket,
)
from face_retarget.live.tokens import TOKEN_REFUSED, token_matches

MAX_PENDING_ANSWERS = 256   # tcp_json frames read but not yet answered, per connection
NO_COMMANDS_NOTE = 'frame accepted; no safe commands yet'


@dataclass
class ServerLimits:
    """tcp_json's bounds on clients (the node's parameters and their defaults)."""

    max_frame_bytes: int = MAX_FRAME_BYTES   # longest line
    answer_wait: float = 0.05                # seconds to wait for the commands of a frame
    max_clients: int = 8                     # simultaneous connections
    client_timeout: float = 5.0              # seconds a client may go without completing a line
    first_frame_timeout: float = 3.0         # seconds a new connection has for a valid frame
    partial_line_timeout: float = 2.0        # seconds to finish a line once its first byte came


@dataclass
class PendingAnswer:
    """A frame read from a connection and waiting for its answer line."""

    t: float | None             # the frame's time, echoed as "ack" (None: not readable)
    commands_seq: int           # how many commands had arrived when the frame was published
    deadline: float             # monotonic time after which the latest commands answer it
    ready: bytes | None = None  # an answer fixed when the frame was read (a refusal)

    @classmethod
    def refused(cls, t: float | None, error: str) -> PendingAnswer:
        """The answer to a refused line: null commands and the reason."""
        return cls(t, 0, 0.0, encode_answer(t, None, error=error))


def frame_field(line: bytes, key: str) -> object:
    """One top-level field of a line, if it is a readable JSON object (else None)."""
    try:
        return json.loads(line).get(key)
    except (ValueError, AttributeError, RecursionError):
        return None


def frame_time(line: bytes) -> float | None:
    """The "t" of a refused frame, if it has a readable one (so the client can match it)."""
    t = frame_field(line, 't')
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        return None
    return float(t)


class TcpJsonServer:
    """Newline-delimited JSON frames in, one answer line per frame out (see the module doc)."""

    def __init__(self, host: str, port: int, publish: Publish, warn: Warn, *,
                 limits: ServerLimits | None = None, allowed: ClientFilter | None = None,
                 max_pending: int = MAX_PENDING_ANSWERS, token: bytes | None = None) -> None:
        self.limits = limits or ServerLimits()
        self._token = token  # None: none required (`live.tokens`); never logged
        self.allowed = allowed or ClientFilter()
        self.max_pending = max_pending
        self.accepted = 0   # frames published
        self._publish, self._warn = publish, warn
        # The latest commands for the answers; `_seq` counts them so a connection can wait
        # for the first one newer than its frame.
        self._commands_lock = threading.Condition()
        self._commands: list[float] | None = None
        self._seq = 0
        self._stop = threading.Event()
        self._threads = DaemonThreads()
        # A slot is given back before its socket closes, so a client that has seen the close
        # can reconnect at once (counting live threads raced with that).
        self._slots = ConnectionSlots()
        self.sock = listening_socket(host, port, socket.SOCK_STREAM)
        self.port: int = self.sock.getsockname()[1]
        # The system's default backlog, not max_clients: a client over the limit is then
        # accepted and closed at once instead of waiting in SYN retries (a second or more).
        self.sock.listen()
        self._threads.spawn(self._accept_loop)

    def update_commands(self, commands: Sequence[float]) -> None:
        """New safe commands: they answer the frames waiting for them."""
        with self._commands_lock:
            self._commands = [float(c) for c in commands]
            self._seq += 1
            self._commands_lock.notify_all()

    def open_connections(self) -> dict[str, float]:
        """Client address -> seconds it has been connected."""
        return self._slots.ages(time.monotonic())

    def close(self) -> None:
        """Stop accepting and reading, close every connection, join the threads."""
        self._stop.set()
        with self._commands_lock:
            self._commands_lock.notify_all()
        self.sock.close()
        self._threads.join(timeout=2 * POLL + self.limits.answer_wait)

    # ---- connections --------------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, addr = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # socket closed: shutting down
            client = f'{addr[0]}:{addr[1]}'
            if not self.allowed.allows(addr[0]):
                self._warn('not_allowed', f'refused connection from {client}: '
                           'not in allowed_clients')
                conn.close()
                continue
            self._admit(conn, client)

    def _admit(self, conn: socket.socket, client: str) -> None:
        """A slot for a new client (evicting the quietest idle one if need be), or close it."""
        max_clients = self.limits.max_clients
        now = time.monotonic()
        connection = Connection(client, now, conn)
        admission = self._slots.admit(connection, max_clients, now)
        if not admission.admitted:
            self._warn('too_many_clients', f'refused {client}: max_clients ({max_clients}) '
                       'connections open, all streaming: ' + ', '.join(
                           f'{c} for {age:.1f} s' for c, age in admission.held))
            conn.close()
            return
        if admission.evicted is not None:
            quiet = admission.evicted.quiet_for(now)
            self._warn('evicted', f'evicted {admission.evicted.client} to make room for {client}: '
                       f'max_clients ({max_clients}) connections open, and it sent no valid '
                       f'frame for {quiet:.1f} s')
        self._threads.spawn(self._serve_client, connection)

    def _deadline_passed(self, connection: Connection, last_line: float,
                         partial_since: float | None) -> tuple[str, str] | None:
        """(reason, text) when the connection ran out of time, else None."""
        now, limits = time.monotonic(), self.limits
        if now - last_line > limits.client_timeout:
            return 'client_timeout', f'no complete line for {limits.client_timeout:g} s'
        if connection.last_valid is None and \
                now - connection.connected_at > limits.first_frame_timeout:
            return 'first_frame_timeout', \
                f'no valid frame in its first {limits.first_frame_timeout:g} s'
        if partial_since is not None and now - partial_since > limits.partial_line_timeout:
            return 'partial_line_timeout', \
                f'a line left unfinished for {limits.partial_line_timeout:g} s'
        return None

    def _serve_client(self, connection: Connection) -> None:
        """Read frames and publish them as they come; a second thread answers them in order."""
        conn, client = connection.sock, connection.client
        assert conn is not None
        splitter = LineSplitter(self.limits.max_frame_bytes)
        conn.settimeout(POLL)
        pending: collections.deque[PendingAnswer] = collections.deque()
        done = threading.Event()
        answerer = threading.Thread(target=self._answer_loop, args=(conn, pending, done),
                                    daemon=True)
        answerer.start()
        last_line = time.monotonic()  # a trickle of bytes without a newline does not count
        partial_since: float | None = None  # when the unfinished line began
        token_checked = False                # its first line carries the token
        try:
            while not self._stop.is_set() and answerer.is_alive() \
                    and not connection.evicted.is_set():
                passed = self._deadline_passed(connection, last_line, partial_since)
                if passed is not None:
                    self._warn(passed[0], f'dropped {client}: {passed[1]}')
                    return
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not data:
                    return  # client closed (or evicted: its socket was shut down)
                splitter.max_bytes = self.limits.max_frame_bytes
                items = splitter.feed(data)
                now = time.monotonic()
                if items:
                    last_line = now
                if not splitter.in_line:
                    partial_since = None
                elif items or partial_since is None:
                    partial_since = now
                for item in items:
                    if isinstance(item, IngestError):
                        self._refuse(client, item)
                        entry = PendingAnswer.refused(None, str(item))
                    elif token_checked or self._token_accepted(item, client):
                        token_checked = True
                        entry = self._handle_line(item, connection)
                    else:
                        self._queue(pending, PendingAnswer.refused(frame_time(item), TOKEN_REFUSED))
                        return  # answered, then closed: nothing it sent is published
                    self._queue(pending, entry)
        finally:
            done.set()
            with self._commands_lock:
                self._commands_lock.notify_all()
            answerer.join(timeout=2 * POLL + self.limits.answer_wait)
            self._slots.release(connection)
            conn.close()

    # ---- frames and answers -------------------------------------------------------------
    def _queue(self, pending: collections.deque[PendingAnswer], entry: PendingAnswer) -> None:
        """Hand a line's answer to the answering thread (waiting while max_pending wait)."""
        with self._commands_lock:
            while len(pending) >= self.max_pending and not self._stop.is_set():
                self._commands_lock.wait(POLL)
            pending.append(entry)
            self._commands_lock.notify_all()

    def _token_accepted(self, line: bytes, client: str) -> bool:
        """Whether a connection's first line carries the token, if one is set.

        A token sent to a node without one is served, with a warning.
        """
        given = frame_field(line, 'token')
        if self._token is None:
            if given is not None:
                self._warn('token_not_required', f'{client} sent a token, but this node has '
                           'none configured: serving it')
            return True
        if token_matches(self._token, given):
            return True
        self._warn('bad_token', f'refused {client}: '
                   + ('no token' if given is None else 'wrong token') + ' in its first frame')
        return False

    def _handle_line(self, line: bytes, connection: Connection) -> PendingAnswer:
        """Decode and publish one line; what its answer waits for."""
        try:
            frame = decode_json_frame(line, self.limits.max_frame_bytes)
        except IngestError as exc:
            self._refuse(connection.client, exc)
            return PendingAnswer.refused(frame_time(line), str(exc))
        with self._commands_lock:
            seq = self._seq
        if not self._publish(frame.blendshapes):
            return PendingAnswer.refused(frame.t, 'ingest is shutting down')
        self.accepted += 1
        connection.last_valid = time.monotonic()
        return PendingAnswer(frame.t, seq, time.monotonic() + self.limits.answer_wait)

    def _refuse(self, client: str, exc: IngestError) -> None:
        self._warn(exc.reason, f'dropped frame from {client}: {exc}')

    def _answer_if_ready(self, entry: PendingAnswer) -> bytes | None:
        """The answer line of a pending frame once it can be given, else None (call locked).

        Ready when commands arrived after the frame was published, when its `answer_wait` ran
        out (the latest commands then), or at once when no commands ever arrived (calibration
        pending: nothing is being solved, so nothing will come).
        """
        if entry.ready is not None:
            return entry.ready
        if self._commands is None:
            return encode_answer(entry.t, None, note=NO_COMMANDS_NOTE)
        if self._seq != entry.commands_seq or time.monotonic() >= entry.deadline:
            return encode_answer(entry.t, self._commands)
        return None

    def _answer_loop(self, conn: socket.socket, pending: collections.deque[PendingAnswer],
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
                    wait = pending[0].deadline - time.monotonic() if pending else POLL
                    self._commands_lock.wait(max(1e-3, min(wait, POLL)))
            try:
                conn.sendall(answer)
            except OSError:
                return
