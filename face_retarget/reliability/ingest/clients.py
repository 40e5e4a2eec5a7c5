"""What the ingest attacks share: their limits, the counts they keep, what the node published,
and a client that talks tcp_json to it (`attacks` uses these; `fuzz` reads the counts)."""

from __future__ import annotations

import json
import socket
from collections import Counter
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np

from face_retarget.live.ingest import encode_json_frame
from face_retarget.reliability.ingest.inputs import valid_shapes
from face_retarget.testing.observer import TopicRecorder
from face_retarget.testing.sockets import server_connections
from face_retarget.testing.waiting import wait_until

MAX_CLIENTS = 4
CLIENT_TIMEOUT = 1.0
RSS_GROWTH_LIMIT_KIB = 40 * 1024  # "bounded": a leak per input would blow far past this
BATCH = 250                        # malformed inputs between two valid frames
FIRST_FRAME_TIMEOUT = 60.0         # a fuzz connection sends BATCH bad lines before a valid one
STREAM_PERIOD = 1 / 60             # seconds between a streaming phone's frames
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


def read_answer(reader: BinaryIO, what: str, stats: FuzzStats) -> dict[str, object] | None:
    """The node's next answer line as JSON; None (noted in `stats`) when none came."""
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


def connect_client(port: int) -> tuple[socket.socket, BinaryIO]:
    """A tcp_json connection to the node and a line reader on it."""
    sock = socket.create_connection(('127.0.0.1', port), timeout=10)
    return sock, sock.makefile('rb')


def close_client(sock: socket.socket, reader: BinaryIO) -> None:
    """Close both: while its makefile reader is open, sock.close() leaves the connection up,
    and it would go on holding one of the node's max_clients slots."""
    reader.close()
    sock.close()


def serve_valid(port: int, published: Published, rng: np.random.Generator, stats: FuzzStats,
                sock: socket.socket | None = None, reader: BinaryIO | None = None) -> None:
    """A valid frame must be answered without error and published."""
    if sock is None or reader is None:
        own = connect_client(port)
        try:
            serve_valid(port, published, rng, stats, *own)
        finally:
            close_client(*own)
        return
    shapes = valid_shapes(rng)
    key = published.expect(shapes)
    t = float(rng.uniform(0, 1e6))
    stats.valid_sent += 1
    start = published.mark()
    sock.sendall(encode_json_frame(t, shapes))
    answer = read_answer(reader, 'valid frame', stats)
    if answer is not None and answer.get('ack') == t and 'error' not in answer \
            and published.wait_seen(key, start, 5.0):
        stats.valid_served += 1
    elif answer is not None:
        stats.notes.append(f'valid frame not served: answer {answer}')


def wait_until_no_connection(port: int, stats: FuzzStats, what: str) -> None:
    """Until the node has closed every connection (and so freed every slot)."""
    if not wait_until(lambda: not server_connections(port), 10):
        stats.notes.append(f'{what}: the node still holds {len(server_connections(port))} '
                           'connections 10 s after their clients closed them')
