"""The attacks of `ingest_fuzz` on a running `blendshape_ingest`, one protocol each.

tcp_json: malformed lines on one connection (a valid frame after every batch), megabyte lines
without a newline, phones closing mid-frame, more simultaneous connections than max_clients,
slow clients that never finish a line. livelink_udp: malformed datagrams (a valid one after
every batch). What happened goes into a FuzzStats; nothing here decides whether it survived.
When the node must have done something with its connections (accepted, closed), the kernel's
view of its port says so (`testing.sockets`).
"""

from __future__ import annotations

import json
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np

from face_retarget.data.livelink import encode_livelink_packet
from face_retarget.live.ingest import encode_json_frame
from face_retarget.reliability.ingest_inputs import malformed_datagram, malformed_json_line, valid_shapes
from face_retarget.testing.observer import TopicRecorder
from face_retarget.testing.processes import NodeProcess
from face_retarget.testing.sockets import accept_queue, server_connections
from face_retarget.testing.waiting import wait_until

MAX_CLIENTS = 4
CLIENT_TIMEOUT = 1.0
RSS_GROWTH_LIMIT_KIB = 40 * 1024  # "bounded": a leak per input would blow far past this
BATCH = 250                        # malformed inputs between two valid frames
RAW = 'blendshapes/raw'


@dataclass
class FuzzStats:
    """Counts of the inputs tried, by kind, and of what the node did with them."""

    protocol: str
    inputs: Counter[str] = field(default_factory=Counter)
    answered_with_error: int = 0
    unanswered: list[str] = field(default_factory=list)
    valid_sent: int = 0
    valid_served: int = 0
    published: int = 0
    published_invalid: int = 0
    rss_start_kib: int = 0
    rss_peak_kib: int = 0
    rss_end_kib: int = 0
    alive: bool = False
    exit_code: int | None = None
    traceback: bool = False
    flood: str = ''
    flood_refused: int = 0
    slow_dropped_after: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        """Hostile inputs tried, all kinds together."""
        return sum(self.inputs.values())

    @property
    def ok(self) -> bool:
        """Whether nothing invalid was published and every valid frame was served."""
        return (self.alive and self.exit_code == 0 and not self.traceback
                and self.published_invalid == 0 and not self.unanswered
                and self.valid_served == self.valid_sent
                and self.rss_peak_kib - self.rss_start_kib < RSS_GROWTH_LIMIT_KIB
                and not self.notes)


class Published:
    """Every blendshapes/raw message, checked against what was sent validly."""

    def __init__(self, recorder: TopicRecorder) -> None:
        self.recorder = recorder
        self.valid: set[bytes] = set()

    def expect(self, shapes: np.ndarray) -> bytes:
        """The frame encoded, remembered as one that must come out on blendshapes/raw."""
        key = np.asarray(shapes, dtype=np.float32).tobytes()
        self.valid.add(key)
        return key

    def mark(self) -> int:
        """Where the messages from now on start (for `wait_seen`)."""
        return self.recorder.count(RAW)

    def wait_seen(self, key: bytes, start: int, timeout: float) -> bool:
        """Until a message from index `start` on carries exactly the values of `key`."""
        return self.recorder.wait_for(
            RAW, start=start, timeout=timeout,
            predicate=lambda v: np.asarray(v, dtype=np.float32).tobytes() == key)

    def messages(self) -> list[np.ndarray]:
        """Every blendshapes/raw message published so far."""
        return [np.asarray(m.values, dtype=np.float32) for m in self.recorder.messages(RAW)]

    def invalid(self) -> int:
        """Published messages that are not a valid frame (the goal: 0)."""
        bad = 0
        for m in self.messages():
            ok = (m.shape == (52,) and np.isfinite(m).all() and (m >= 0).all() and (m <= 1).all()
                  and m.tobytes() in self.valid)
            bad += not ok
        return bad


def _read_answer(reader: BinaryIO, what: str, stats: FuzzStats) -> dict[str, object] | None:
    try:
        line = reader.readline()
    except OSError as exc:
        stats.unanswered.append(f'{what}: {exc}')
        return None
    if not line:
        stats.unanswered.append(f'{what}: connection closed')
        return None
    answer: dict[str, object] = json.loads(line)
    return answer


def _connect(port: int) -> tuple[socket.socket, BinaryIO]:
    sock = socket.create_connection(('127.0.0.1', port), timeout=10)
    return sock, sock.makefile('rb')


def _close(sock: socket.socket, reader: BinaryIO) -> None:
    """Close both: while its makefile reader is open, sock.close() leaves the connection up,
    and it would go on holding one of the node's max_clients slots."""
    reader.close()
    sock.close()


def serve_valid(port: int, published: Published, rng: np.random.Generator, stats: FuzzStats,
                sock: socket.socket | None = None, reader: BinaryIO | None = None) -> None:
    """A valid frame must be answered without error and published."""
    if sock is None or reader is None:
        own = _connect(port)
        try:
            serve_valid(port, published, rng, stats, *own)
        finally:
            _close(*own)
        return
    shapes = valid_shapes(rng)
    key = published.expect(shapes)
    t = float(rng.uniform(0, 1e6))
    stats.valid_sent += 1
    start = published.mark()
    sock.sendall(encode_json_frame(t, shapes))
    answer = _read_answer(reader, 'valid frame', stats)
    if answer is not None and answer.get('ack') == t and 'error' not in answer \
            and published.wait_seen(key, start, 5.0):
        stats.valid_served += 1
    elif answer is not None:
        stats.notes.append(f'valid frame not served: answer {answer}')


def _holds_no_connection(port: int, stats: FuzzStats, what: str) -> None:
    """Until the node has closed every connection (and so freed every slot)."""
    if not wait_until(lambda: not server_connections(port), 10):
        stats.notes.append(f'{what}: the node still holds {len(server_connections(port))} '
                           'connections 10 s after their clients closed them')


def _malformed_lines(port: int, n: int, published: Published, rng: np.random.Generator,
                     stats: FuzzStats, ingest: NodeProcess) -> None:
    sock, reader = _connect(port)
    for k in range(n):
        kind, line = malformed_json_line(rng)
        stats.inputs[kind] += 1
        try:
            sock.sendall(line + b'\n')
        except OSError as exc:
            stats.unanswered.append(f'{kind}: send failed ({exc})')
            _close(sock, reader)
            sock, reader = _connect(port)
            continue
        answer = _read_answer(reader, kind, stats)
        if answer is None:
            _close(sock, reader)
            sock, reader = _connect(port)
        elif answer.get('commands') is None and answer.get('error'):
            stats.answered_with_error += 1
        else:
            stats.unanswered.append(f'{kind}: answered without an error: {answer}')
        if (k + 1) % BATCH == 0:
            serve_valid(port, published, rng, stats, sock, reader)
            stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())
    _close(sock, reader)

    # A megabyte without a newline, in pieces: refused once, never buffered, then served.
    rounds = max(1, n // 2000)
    for _ in range(rounds):
        sock, reader = _connect(port)
        stats.inputs['megabyte_line'] += 1
        for _ in range(16):
            sock.sendall(rng.bytes(65536).replace(b'\n', b'.'))
        sock.sendall(b'\n')
        answer = _read_answer(reader, 'megabyte_line', stats)
        if answer is not None and 'longer than the limit' in str(answer.get('error') or ''):
            stats.answered_with_error += 1
        elif answer is not None:
            stats.unanswered.append(f'megabyte_line: answer {answer}')
        serve_valid(port, published, rng, stats, sock, reader)
        _close(sock, reader)
        stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())

    # A phone closing mid-frame: half a line, then gone; the next connection is served.
    for _ in range(rounds):
        stats.inputs['closed_mid_frame'] += 1
        sock = socket.create_connection(('127.0.0.1', port), timeout=10)
        frame = encode_json_frame(1.0, valid_shapes(rng))
        sock.sendall(frame[:len(frame) // 2])
        sock.close()
        serve_valid(port, published, rng, stats)


def _flood(port: int, published: Published, rng: np.random.Generator, stats: FuzzStats) -> None:
    """More connections than allowed: exactly max_clients are served, the rest closed at once."""
    _holds_no_connection(port, stats, 'before the flood')
    flood = [socket.create_connection(('127.0.0.1', port), timeout=5) for _ in range(3 * MAX_CLIENTS)]
    stats.inputs['connections_over_max_clients'] += len(flood)
    # Every one accepted (and kept or refused) before any frame: a slot freed by client_timeout
    # must not go to a late one. Well within client_timeout, so the kept ones are still held.
    if not wait_until(lambda: not accept_queue(port), 5):
        stats.notes.append(f'{len(accept_queue(port))} flood connections not accepted within 5 s')
    refused = served = 0
    for s in flood:
        shapes = valid_shapes(rng)
        published.expect(shapes)
        t = float(rng.uniform(0, 1e6))
        try:
            s.sendall(encode_json_frame(t, shapes))
            with s.makefile('rb') as reader:
                line = reader.readline()
        except OSError:  # closed with our frame unread: a reset
            line = b''
        if not line:
            refused += 1
        elif json.loads(line).get('ack') == t:
            served += 1
    if served != MAX_CLIENTS or refused != len(flood) - MAX_CLIENTS:
        stats.notes.append(f'{len(flood)} simultaneous connections: {served} served and '
                           f'{refused} refused, expected {MAX_CLIENTS} served (max_clients)')
    stats.flood_refused = refused
    stats.flood = f'{served} of {len(flood)} simultaneous connections served, {refused} refused'
    for s in flood:
        s.close()
    _holds_no_connection(port, stats, 'after the flood')


def _slow_clients(port: int, published: Published, rng: np.random.Generator,
                  stats: FuzzStats) -> None:
    """Slow clients that never finish a line hold every slot; client_timeout frees them."""
    slow = [socket.create_connection(('127.0.0.1', port), timeout=5) for _ in range(MAX_CLIENTS)]
    stats.inputs['slow_clients'] += len(slow)
    start = time.monotonic()
    open_ = list(slow)
    partial = encode_json_frame(2.0, valid_shapes(rng))
    pos = 0
    while open_ and time.monotonic() - start < 10 * CLIENT_TIMEOUT:
        for s in list(open_):
            try:
                s.sendall(partial[pos % (len(partial) - 1):pos % (len(partial) - 1) + 1])
                s.settimeout(0.01)
                if s.recv(1) == b'':
                    open_.remove(s)
            except TimeoutError:
                pass
            except OSError:
                open_.remove(s)
        pos += 1
        time.sleep(0.1)  # paces the trickle: one byte per client every 0.1 s (not a wait)
    stats.slow_dropped_after = time.monotonic() - start
    if open_:
        stats.notes.append(f'{len(open_)} slow clients still connected after '
                           f'{10 * CLIENT_TIMEOUT:g} s')
    for s in slow:
        s.close()
    # The slots are free again: a valid frame is served at once.
    serve_valid(port, published, rng, stats)


def tcp_attacks(port: int, n: int, published: Published, rng: np.random.Generator,
                stats: FuzzStats, ingest: NodeProcess) -> None:
    """`n` malformed lines and the connection-level attacks; ends with a valid frame served."""
    _malformed_lines(port, n, published, rng, stats, ingest)
    _flood(port, published, rng, stats)
    _slow_clients(port, published, rng, stats)


def udp_attacks(port: int, n: int, published: Published, rng: np.random.Generator,
                stats: FuzzStats, ingest: NodeProcess) -> None:
    """`n` malformed datagrams, a valid one after every batch and at the end."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def valid_packet(k: int) -> None:
        shapes = valid_shapes(rng)
        key = published.expect(shapes)
        stats.valid_sent += 1
        start = published.mark()
        for _ in range(3):  # best effort both on UDP and on the topic: a few tries
            sock.sendto(encode_livelink_packet(shapes, frame=k), ('127.0.0.1', port))
            if published.wait_seen(key, start, 2.0):
                stats.valid_served += 1
                return
        stats.notes.append(f'valid packet after input {k} not published')

    for k in range(n):
        kind, data = malformed_datagram(rng)
        stats.inputs[kind] += 1
        sock.sendto(data, ('127.0.0.1', port))
        if k % 20 == 0:
            time.sleep(0.002)  # UDP has no flow control: keep the socket buffer from dropping
        if (k + 1) % BATCH == 0:
            valid_packet(k)
            stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())
    if n % BATCH:
        # The last inputs are in once a valid packet after them is (the node handles them in
        # order): then the published messages can be counted.
        valid_packet(n)
    sock.close()
