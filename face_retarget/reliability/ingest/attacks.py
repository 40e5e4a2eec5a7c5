"""The attacks of `ingest_fuzz` on a running `blendshape_ingest`, one protocol each.

tcp_json: malformed lines on one connection (a valid frame after every batch), megabyte lines
without a newline, phones closing mid-frame, more simultaneous connections than max_clients
beside a streaming phone,
slow clients that never finish a line (the slow loris attack has a check of its own,
`slow_loris`). livelink_udp: malformed datagrams (a valid one after
every batch). What happened goes into a FuzzStats; nothing here decides whether it survived.
When the node must have done something with its connections (accepted, closed), the kernel's
view of its port says so (`testing.sockets`).
"""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np

from face_retarget.data.livelink import encode_livelink_packet
from face_retarget.live.ingest import encode_json_frame
from face_retarget.reliability.ingest.clients import (
    BATCH,
    CLIENT_TIMEOUT,
    MAX_CLIENTS,
    STREAM_PERIOD,
    FuzzStats,
    Published,
    close_client,
    connect_client,
    read_answer,
    serve_valid,
    wait_until_no_connection,
)
from face_retarget.reliability.ingest.inputs import malformed_datagram, malformed_json_line, valid_shapes
from face_retarget.testing.processes import NodeProcess
from face_retarget.testing.sockets import accept_queue
from face_retarget.testing.waiting import wait_until


def _malformed_lines(port: int, n: int, published: Published, rng: np.random.Generator,
                     stats: FuzzStats, ingest: NodeProcess) -> None:
    sock, reader = connect_client(port)
    for k in range(n):
        kind, line = malformed_json_line(rng)
        stats.inputs[kind] += 1
        try:
            sock.sendall(line + b'\n')
        except OSError as exc:
            stats.unanswered.append(f'{kind}: send failed ({exc})')
            close_client(sock, reader)
            sock, reader = connect_client(port)
            continue
        answer = read_answer(reader, kind, stats)
        if answer is None:
            close_client(sock, reader)
            sock, reader = connect_client(port)
        elif answer.get('commands') is None and answer.get('error'):
            stats.answered_with_error += 1
        else:
            stats.unanswered.append(f'{kind}: answered without an error: {answer}')
        if (k + 1) % BATCH == 0:
            serve_valid(port, published, rng, stats, sock, reader)
            stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())
    close_client(sock, reader)

    # A megabyte without a newline, in pieces: refused once, never buffered, then served.
    rounds = max(1, n // 2000)
    for _ in range(rounds):
        sock, reader = connect_client(port)
        stats.inputs['megabyte_line'] += 1
        for _ in range(16):
            sock.sendall(rng.bytes(65536).replace(b'\n', b'.'))
        sock.sendall(b'\n')
        answer = read_answer(reader, 'megabyte_line', stats)
        if answer is not None and 'longer than the limit' in str(answer.get('error') or ''):
            stats.answered_with_error += 1
        elif answer is not None:
            stats.unanswered.append(f'megabyte_line: answer {answer}')
        serve_valid(port, published, rng, stats, sock, reader)
        close_client(sock, reader)
        stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())

    # A phone closing mid-frame: half a line, then gone; the next connection is served.
    for _ in range(rounds):
        stats.inputs['closed_mid_frame'] += 1
        sock = socket.create_connection(('127.0.0.1', port), timeout=10)
        frame = encode_json_frame(1.0, valid_shapes(rng))
        sock.sendall(frame[:len(frame) // 2])
        sock.close()
        serve_valid(port, published, rng, stats)


class _Streamer:
    """A phone streaming valid frames on its own connection, in a thread, every answer checked."""

    def __init__(self, port: int, published: Published, rng: np.random.Generator) -> None:
        self.sock, self.reader = connect_client(port)
        self.published, self.rng = published, rng
        self.sent = self.served = 0
        self.problems: list[str] = []
        self._stop = threading.Event()
        self.send_one()  # streaming from the start
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send_one(self) -> None:
        """One valid frame, answered with its own "ack" or counted as not served."""
        shapes = valid_shapes(self.rng)
        self.published.expect(shapes)
        t = float(self.rng.uniform(0, 1e6))
        self.sent += 1
        try:
            self.sock.sendall(encode_json_frame(t, shapes))
            line = self.reader.readline()
        except OSError as exc:
            line = f'{exc}'.encode()
        if line and json.loads(line).get('ack') == t:
            self.served += 1
        elif len(self.problems) < 3:
            self.problems.append(f'streaming phone: frame not served ({line[:200]!r})')

    def _run(self) -> None:
        while not self._stop.wait(STREAM_PERIOD) and self.served == self.sent:
            self.send_one()

    def stop(self, stats: FuzzStats) -> None:
        """Stop streaming; its frames count as valid frames sent and served."""
        self._stop.set()
        self._thread.join(10)
        stats.valid_sent += self.sent
        stats.valid_served += self.served
        stats.notes += self.problems
        close_client(self.sock, self.reader)


def _flood(port: int, published: Published, rng: np.random.Generator, stats: FuzzStats) -> None:
    """More connections than allowed while a phone streams: each new one takes the slot of the
    quietest silent one (never the phone's), so the newest max_clients - 1 are served and the
    rest evicted, and the phone is served throughout."""
    wait_until_no_connection(port, stats, 'before the flood')
    phone = _Streamer(port, published, rng)
    flood = [socket.create_connection(('127.0.0.1', port), timeout=5) for _ in range(3 * MAX_CLIENTS)]
    stats.inputs['connections_over_max_clients'] += len(flood)
    # Every one accepted (and kept or evicted) before any frame, well within the deadlines.
    if not wait_until(lambda: not accept_queue(port), 5):
        stats.notes.append(f'{len(accept_queue(port))} flood connections not accepted within 5 s')
    phone.stop(stats)
    refused = served = 0
    kept = MAX_CLIENTS - 1  # the phone holds one slot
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
    if served != kept or refused != len(flood) - kept:
        stats.notes.append(f'{len(flood)} simultaneous connections beside a streaming phone: '
                           f'{served} served and {refused} evicted, expected {kept} served')
    stats.flood_refused = refused
    stats.flood = (f'{len(flood)} simultaneous connections beside a streaming phone: the phone '
                   f'served {phone.served}/{phone.sent}, the newest {served} served, '
                   f'{refused} evicted')
    for s in flood:
        s.close()
    wait_until_no_connection(port, stats, 'after the flood')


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
