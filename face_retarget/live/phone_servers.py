"""The sockets phones send frames to, without ROS: the tcp_json server and the Live Link UDP
receiver that `blendshape_ingest` runs.

Both validate every frame with `live.ingest` before handing it to a `publish` callback, and
report every refusal to a `warn(reason, text)` callback (the node rate-limits it). Sockets are
served by background threads, one per TCP client, so a slow or hostile client never stalls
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
`max_frame_bytes` per line (a longer one is refused and skipped, never buffered),
`max_clients` simultaneous connections (more are closed at once), and `client_timeout`: a
client that completes no line for that long (one trickling bytes of a line it never finishes,
or an idle one) is disconnected, so such clients cannot hold every slot. `allowed` filters
clients by address (a TCP client not allowed is closed at once, unanswered).
"""

from __future__ import annotations

import collections
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from face_retarget.live.ingest import (
    MAX_FRAME_BYTES,
    ClientFilter,
    IngestError,
    LineSplitter,
    decode_json_frame,
    decode_livelink_datagram,
    encode_answer,
)

POLL = 0.2                  # seconds: how often blocking socket calls look up to see if we stop
MAX_PENDING_ANSWERS = 256   # tcp_json frames read but not yet answered, per connection
NO_COMMANDS_NOTE = 'frame accepted; no safe commands yet'

Publish = Callable[[np.ndarray], bool]   # 52 blendshapes -> published (False: shutting down)
Warn = Callable[[str, str], None]        # (reason key, text) of a refusal


class ListenError(OSError):
    """The server socket could not be bound; the message names the address and the reason."""


def listening_socket(host: str, port: int, kind: socket.SocketKind) -> socket.socket:
    """A socket bound to host:port (port 0: any free one), polling every POLL seconds."""
    sock = socket.socket(socket.AF_INET6 if ':' in host else socket.AF_INET, kind)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ListenError(f'cannot listen on {host}:{port}: {exc.strerror or exc}') from None
    sock.settimeout(POLL)
    return sock


@dataclass
class ServerLimits:
    """tcp_json's bounds on clients (the node's parameters and their defaults)."""

    max_frame_bytes: int = MAX_FRAME_BYTES   # longest line
    answer_wait: float = 0.05                # seconds to wait for the commands of a frame
    max_clients: int = 8                     # simultaneous connections
    client_timeout: float = 5.0              # seconds a client may go without completing a line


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


def frame_time(line: bytes) -> float | None:
    """The "t" of a refused frame, if it has a readable one (so the client can match it)."""
    try:
        t = json.loads(line).get('t')
    except (ValueError, AttributeError, RecursionError):
        return None
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        return None
    return float(t)


class _Threads:
    """The daemon threads a server starts, joined when it closes."""

    def __init__(self) -> None:
        self._threads: list[threading.Thread] = []

    def spawn(self, target: Callable[..., None], *args: Any) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True)
        thread.start()
        self._threads = [t for t in self._threads if t.is_alive()] + [thread]

    def join(self, timeout: float) -> None:
        for thread in self._threads:
            thread.join(timeout=timeout)


class TcpJsonServer:
    """Newline-delimited JSON frames in, one answer line per frame out (see the module doc)."""

    def __init__(self, host: str, port: int, publish: Publish, warn: Warn, *,
                 limits: ServerLimits | None = None, allowed: ClientFilter | None = None,
                 max_pending: int = MAX_PENDING_ANSWERS) -> None:
        self.limits = limits or ServerLimits()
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
        self._threads = _Threads()
        # A slot is given back before its socket closes, so a client that has seen the close
        # can reconnect at once (counting live threads raced with that).
        self._open: dict[str, float] = {}  # client -> connected at (monotonic)
        self._open_lock = threading.Lock()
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
        now = time.monotonic()
        with self._open_lock:
            return {client: now - t for client, t in self._open.items()}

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
            max_clients = self.limits.max_clients
            with self._open_lock:
                now = time.monotonic()
                held = {c: now - t for c, t in self._open.items()}
                if len(held) < max_clients:
                    self._open[client] = now
            if len(held) >= max_clients:
                self._warn('too_many_clients', f'refused {client}: max_clients ({max_clients}) '
                           'connections open: ' + ', '.join(
                               f'{c} for {age:.1f} s' for c, age in held.items()))
                conn.close()
                continue
            self._threads.spawn(self._serve_client, conn, client)

    def _serve_client(self, conn: socket.socket, client: str) -> None:
        """Read frames and publish them as they come; a second thread answers them in order."""
        splitter = LineSplitter(self.limits.max_frame_bytes)
        conn.settimeout(POLL)
        pending: collections.deque[PendingAnswer] = collections.deque()
        done = threading.Event()
        answerer = threading.Thread(target=self._answer_loop, args=(conn, pending, done),
                                    daemon=True)
        answerer.start()
        last_line = time.monotonic()  # a trickle of bytes without a newline does not count
        try:
            while not self._stop.is_set() and answerer.is_alive():
                timeout = self.limits.client_timeout
                if time.monotonic() - last_line > timeout:
                    self._warn('client_timeout',
                               f'dropped {client}: no complete line for {timeout:g} s')
                    return
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not data:
                    return  # client closed
                splitter.max_bytes = self.limits.max_frame_bytes
                items = splitter.feed(data)
                if items:
                    last_line = time.monotonic()
                for item in items:
                    if isinstance(item, IngestError):
                        self._refuse(client, item)
                        entry = PendingAnswer.refused(None, str(item))
                    else:
                        entry = self._handle_line(item, client)
                    with self._commands_lock:
                        while len(pending) >= self.max_pending and not self._stop.is_set():
                            self._commands_lock.wait(POLL)
                        pending.append(entry)
                        self._commands_lock.notify_all()
        finally:
            done.set()
            with self._commands_lock:
                self._commands_lock.notify_all()
            answerer.join(timeout=2 * POLL + self.limits.answer_wait)
            with self._open_lock:
                self._open.pop(client, None)
            conn.close()

    # ---- frames and answers -------------------------------------------------------------
    def _handle_line(self, line: bytes, client: str) -> PendingAnswer:
        """Decode and publish one line; what its answer waits for."""
        try:
            frame = decode_json_frame(line, self.limits.max_frame_bytes)
        except IngestError as exc:
            self._refuse(client, exc)
            return PendingAnswer.refused(frame_time(line), str(exc))
        with self._commands_lock:
            seq = self._seq
        if not self._publish(frame.blendshapes):
            return PendingAnswer.refused(frame.t, 'ingest is shutting down')
        self.accepted += 1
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


class LiveLinkUdpReceiver:
    """Live Link Face datagrams in; face-less packets are skipped silently."""

    def __init__(self, host: str, port: int, publish: Publish, warn: Warn, *,
                 allowed: ClientFilter | None = None) -> None:
        self.allowed = allowed or ClientFilter()
        self.accepted = 0   # frames published
        self._publish, self._warn = publish, warn
        self._stop = threading.Event()
        self.sock = listening_socket(host, port, socket.SOCK_DGRAM)
        self.port: int = self.sock.getsockname()[1]
        self._thread = threading.Thread(target=self._receive_loop, daemon=True)
        self._thread.start()

    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            client = f'{addr[0]}:{addr[1]}'
            try:
                self.allowed.check(addr[0])
                frame = decode_livelink_datagram(data)
            except IngestError as exc:
                self._warn(exc.reason, f'dropped frame from {client}: {exc}')
                continue
            if frame is not None and self._publish(frame.blendshapes):
                self.accepted += 1

    def close(self) -> None:
        """Stop receiving: the socket is closed and the thread ends."""
        self._stop.set()
        self.sock.close()
        self._thread.join(timeout=2 * POLL)
