"""Ingest under attack: malformed input against a real `blendshape_ingest` process.

Both protocols, each in its own node process. Generated (seeded) inputs, invalid by
construction: random bytes, truncated and oversized frames, wrong types, NaN/inf, values out of
range, missing and unknown names, deep nesting, integers too long to convert, bad UTF-8; over
TCP also lines of a megabyte without a newline, slow clients that never finish a line, a phone
closing mid-frame and more connections than `max_clients`. After every batch a valid frame must
still be served. An observer subscribes to blendshapes/raw and checks every message it gets;
the node's RSS is read from /proc throughout; at the end the node must still be running and exit
cleanly on SIGINT.
"""

from __future__ import annotations

import json
import re
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_retarget.data.livelink import MAX_PACKET_BYTES, encode_livelink_packet
from face_retarget.face import arkit
from face_retarget.live.ingest import encode_json_frame
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.observer import GraphObserver, wait_until
from face_retarget.testing.processes import NodeProcess, ros_domain

MAX_FRAME_BYTES = 8192     # the node's max_frame_bytes here: room for 4300-digit integers
MAX_CLIENTS = 4
CLIENT_TIMEOUT = 1.0
RSS_GROWTH_LIMIT_KIB = 40 * 1024  # "bounded": a leak per input would blow far past this
BATCH = 250                        # malformed inputs between two valid frames


# ---- generated inputs -------------------------------------------------------------------
def _valid_shapes(rng: np.random.Generator) -> np.ndarray:
    return np.round(rng.uniform(0, 1, arkit.NUM_BLENDSHAPES), 4)


def _frame_dict(rng: np.random.Generator) -> dict:
    return {'t': float(rng.uniform(0, 1e6)), 'blendshapes': arkit.to_mapping(_valid_shapes(rng))}


def _random_line(rng: np.random.Generator) -> bytes:
    line = rng.bytes(int(rng.integers(1, 400))).replace(b'\n', b'?')
    return line if line.strip() else b'x' + line


def malformed_json_line(rng: np.random.Generator) -> tuple[str, bytes]:
    """One invalid tcp_json line (no newline) and its kind."""
    kind = str(rng.choice([
        'random_bytes', 'truncated', 'wrong_type', 'non_finite', 'out_of_range', 'missing_names',
        'unknown_name', 'oversized', 'deep_nesting', 'huge_integer', 'bad_utf8', 'not_object',
    ]))
    frame = _frame_dict(rng)
    names = list(frame['blendshapes'])
    name = names[int(rng.integers(len(names)))]
    if kind == 'random_bytes':
        return kind, _random_line(rng)
    if kind == 'truncated':
        text = json.dumps(frame).encode()
        return kind, text[:int(rng.integers(1, len(text) - 1))]
    if kind == 'wrong_type':
        bad = [None, 'x', True, [1], {'a': 1}]
        choice = int(rng.integers(3))
        value = bad[int(rng.integers(len(bad)))]
        if choice == 0:
            frame['t'] = value if value is not None or rng.random() < 0.5 else 'now'
        elif choice == 1:
            frame['blendshapes'] = [0.1] * 52 if rng.random() < 0.5 else 'smile'
        else:
            frame['blendshapes'][name] = value
        return kind, json.dumps(frame).encode()
    if kind == 'non_finite':
        token = str(rng.choice(['NaN', 'Infinity', '-Infinity', '1e999']))
        if rng.random() < 0.2:
            frame['t'] = 12345.0
            return kind, json.dumps(frame).encode().replace(b'12345.0', token.encode())
        frame['blendshapes'][name] = 12345.0
        return kind, json.dumps(frame).encode().replace(b'12345.0', token.encode())
    if kind == 'out_of_range':
        frame['blendshapes'][name] = float(rng.choice([-5.0, 1.2, 3.0, 1e300, -1e300]))
        return kind, json.dumps(frame).encode()
    if kind == 'missing_names':
        for drop in rng.choice(names, size=int(rng.integers(1, 52)), replace=False):
            del frame['blendshapes'][drop]
        return kind, json.dumps(frame).encode()
    if kind == 'unknown_name':
        frame['blendshapes'][f'evil_{int(rng.integers(1e6))}'] = 0.5
        return kind, json.dumps(frame).encode()
    if kind == 'oversized':
        frame['padding'] = 'x' * int(rng.integers(MAX_FRAME_BYTES, 4 * MAX_FRAME_BYTES))
        return kind, json.dumps(frame).encode()
    if kind == 'deep_nesting':
        depth = int(rng.integers(1000, MAX_FRAME_BYTES // 2 - 1))
        return kind, b'[' * depth + b']' * depth
    if kind == 'huge_integer':
        digits = b'9' * int(rng.integers(4400, MAX_FRAME_BYTES - 200))
        return kind, b'{"t": ' + digits + b', "blendshapes": {}}'
    if kind == 'bad_utf8':
        text = json.dumps(frame).encode()
        cut = text.index(b'"', 2)
        return kind, text[:cut] + b'\xff\xfe' + text[cut:]
    value = [1, 2] if rng.random() < 0.5 else 'frame'
    return 'not_object', json.dumps(value).encode()


def malformed_datagram(rng: np.random.Generator) -> tuple[str, bytes]:
    """One invalid Live Link datagram and its kind."""
    kind = str(rng.choice(['random_bytes', 'truncated', 'non_finite', 'out_of_range',
                           'too_few_values', 'trailing_bytes', 'oversized', 'bad_utf8',
                           'negative_length']))
    shapes = _valid_shapes(rng)
    if kind == 'random_bytes':
        return kind, rng.bytes(int(rng.integers(0, 2000)))
    if kind == 'non_finite':
        shapes[int(rng.integers(52))] = float(rng.choice([np.nan, np.inf, -np.inf]))
    if kind == 'out_of_range':
        shapes[int(rng.integers(52))] = float(rng.choice([-5.0, 1.2, 7.0, 1e30]))
    packet = encode_livelink_packet(shapes, frame=int(rng.integers(1 << 20)))
    header_end = len(packet) - 61 * 4
    if kind == 'truncated':
        # Anything shorter than the full packet (a cut right after the subject name is a valid
        # face-less packet, which the node rightly skips without publishing).
        cut = int(rng.integers(1, len(packet) - 1))
        return kind, packet[:cut]
    if kind == 'too_few_values':
        count = int(rng.integers(0, 52))
        head = bytearray(packet[:header_end])
        head[-1] = count
        return kind, bytes(head) + packet[header_end:header_end + 4 * count]
    if kind == 'trailing_bytes':
        return kind, packet + rng.bytes(int(rng.integers(1, 64)))
    if kind == 'oversized':
        return kind, packet + b'\0' * (MAX_PACKET_BYTES + int(rng.integers(1, 20000)))
    if kind == 'bad_utf8':
        data = bytearray(packet)
        data[5] = 0xff  # first byte of the device id
        return kind, bytes(data)
    if kind == 'negative_length':
        return kind, packet[:1] + (-int(rng.integers(1, 1 << 30))).to_bytes(4, 'big', signed=True) \
            + packet[5:]
    return kind, packet


# ---- the run ----------------------------------------------------------------------------
@dataclass
class FuzzStats:
    protocol: str
    inputs: Counter = field(default_factory=Counter)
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
        return sum(self.inputs.values())

    @property
    def ok(self) -> bool:
        return (self.alive and self.exit_code == 0 and not self.traceback
                and self.published_invalid == 0 and not self.unanswered
                and self.valid_served == self.valid_sent
                and self.rss_peak_kib - self.rss_start_kib < RSS_GROWTH_LIMIT_KIB
                and not self.notes)


class _Published:
    """Every blendshapes/raw message, checked against what was sent validly."""

    def __init__(self, observer: GraphObserver) -> None:
        from std_msgs.msg import Float32MultiArray

        from face_retarget.nodes.common import SENSOR_QOS

        self.valid: set[bytes] = set()
        self.messages: list[np.ndarray] = []
        self.sub = observer.node.create_subscription(
            Float32MultiArray, 'blendshapes/raw',
            lambda m: self.messages.append(np.asarray(m.data, dtype=np.float32)), SENSOR_QOS)

    def expect(self, shapes: np.ndarray) -> bytes:
        key = np.asarray(shapes, dtype=np.float32).tobytes()
        self.valid.add(key)
        return key

    def seen(self, key: bytes) -> bool:
        return any(m.tobytes() == key for m in self.messages[-50:])

    def invalid(self) -> int:
        bad = 0
        for m in self.messages:
            ok = (m.shape == (52,) and np.isfinite(m).all() and (m >= 0).all() and (m <= 1).all()
                  and m.tobytes() in self.valid)
            bad += not ok
        return bad


def _port(node: NodeProcess, protocol: str) -> int:
    out = node.wait_for_output(f'listening for {protocol}', timeout=30)
    return int(re.search(r'on [\d.]+:(\d+)', out).group(1))


def _read_answer(reader, what: str, stats: FuzzStats) -> dict | None:
    try:
        line = reader.readline()
    except OSError as exc:
        stats.unanswered.append(f'{what}: {exc}')
        return None
    if not line:
        stats.unanswered.append(f'{what}: connection closed')
        return None
    return json.loads(line)


def _connect(port: int) -> tuple[socket.socket, object]:
    sock = socket.create_connection(('127.0.0.1', port), timeout=10)
    return sock, sock.makefile('rb')


def _close(sock: socket.socket, reader) -> None:
    """Close both: while its makefile reader is open, sock.close() leaves the connection up,
    and it would go on holding one of the node's max_clients slots."""
    reader.close()
    sock.close()


def _serve_valid(port: int, published: _Published, rng, stats: FuzzStats, sock=None,
                 reader=None) -> None:
    """A valid frame must be answered without error and published."""
    own = sock is None
    if own:
        sock, reader = _connect(port)
    shapes = _valid_shapes(rng)
    key = published.expect(shapes)
    t = float(rng.uniform(0, 1e6))
    stats.valid_sent += 1
    try:
        sock.sendall(encode_json_frame(t, shapes))
        answer = _read_answer(reader, 'valid frame', stats)
    finally:
        if own:
            _close(sock, reader)
    if answer is not None and answer.get('ack') == t and 'error' not in answer \
            and wait_until(lambda: published.seen(key), 5.0):
        stats.valid_served += 1
    elif answer is not None:
        stats.notes.append(f'valid frame not served: answer {answer}')


def _tcp_attacks(port: int, n: int, published: _Published, rng, stats: FuzzStats,
                 ingest: NodeProcess) -> None:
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
            _serve_valid(port, published, rng, stats, sock, reader)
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
        if answer is not None and 'longer than the limit' in (answer.get('error') or ''):
            stats.answered_with_error += 1
        elif answer is not None:
            stats.unanswered.append(f'megabyte_line: answer {answer}')
        _serve_valid(port, published, rng, stats, sock, reader)
        _close(sock, reader)
        stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())

    # A phone closing mid-frame: half a line, then gone; the next connection is served.
    for _ in range(rounds):
        stats.inputs['closed_mid_frame'] += 1
        sock = socket.create_connection(('127.0.0.1', port), timeout=10)
        frame = encode_json_frame(1.0, _valid_shapes(rng))
        sock.sendall(frame[:len(frame) // 2])
        sock.close()
        _serve_valid(port, published, rng, stats)

    # More connections than allowed: exactly max_clients are served, the rest closed at once.
    time.sleep(0.5)  # the connections above have been closed; let their threads end
    flood = [socket.create_connection(('127.0.0.1', port), timeout=5) for _ in range(3 * MAX_CLIENTS)]
    stats.inputs['connections_over_max_clients'] += len(flood)
    time.sleep(0.2)  # well within client_timeout: the accepted ones are still connected
    refused = served = 0
    for s in flood:
        shapes = _valid_shapes(rng)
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
    time.sleep(0.5)  # the node notices the closed ones within its 0.2 s poll

    # Slow clients that never finish a line hold every slot; client_timeout frees them.
    slow = [socket.create_connection(('127.0.0.1', port), timeout=5) for _ in range(MAX_CLIENTS)]
    stats.inputs['slow_clients'] += len(slow)
    start = time.monotonic()
    open_ = list(slow)
    partial = encode_json_frame(2.0, _valid_shapes(rng))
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
        time.sleep(0.1)
    stats.slow_dropped_after = time.monotonic() - start
    if open_:
        stats.notes.append(f'{len(open_)} slow clients still connected after '
                           f'{10 * CLIENT_TIMEOUT:g} s')
    for s in slow:
        s.close()
    # The slots are free again: a valid frame is served at once.
    _serve_valid(port, published, rng, stats)


def _udp_attacks(port: int, n: int, published: _Published, rng, stats: FuzzStats,
                 ingest: NodeProcess) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(n):
        kind, data = malformed_datagram(rng)
        stats.inputs[kind] += 1
        sock.sendto(data, ('127.0.0.1', port))
        if k % 20 == 0:
            time.sleep(0.002)  # UDP has no flow control: keep the socket buffer from dropping
        if (k + 1) % BATCH == 0:
            shapes = _valid_shapes(rng)
            key = published.expect(shapes)
            stats.valid_sent += 1
            for _ in range(3):  # best effort both on UDP and on the topic: a few tries
                sock.sendto(encode_livelink_packet(shapes, frame=k), ('127.0.0.1', port))
                if wait_until(lambda key=key: published.seen(key), 2.0):
                    stats.valid_served += 1
                    break
            else:
                stats.notes.append(f'valid packet after input {k} not published')
            stats.rss_peak_kib = max(stats.rss_peak_kib, ingest.rss_kib())
    sock.close()


def fuzz_ingest(protocol: str, n: int, workdir: Path, seed: int = 0) -> FuzzStats:
    """`n` generated malformed inputs against a fresh node speaking `protocol`."""
    rng = np.random.default_rng(seed)
    stats = FuzzStats(protocol)
    params = {'protocol': protocol, 'port': 0, 'answer_wait': 0.0,
              'max_frame_bytes': MAX_FRAME_BYTES, 'max_clients': MAX_CLIENTS,
              'client_timeout': CLIENT_TIMEOUT}
    with ros_domain() as domain_id:
        ingest = NodeProcess('blendshape_ingest', domain_id, params, log_dir=workdir)
        observer = None
        try:
            port = _port(ingest, protocol)
            observer = GraphObserver(domain_id, 'reliability_observer', background=True)
            published = _Published(observer)
            if not wait_until(lambda: observer.node.count_publishers('blendshapes/raw') > 0, 30):
                raise RuntimeError('blendshapes/raw never appeared')
            time.sleep(0.5)  # let the subscription match
            stats.rss_start_kib = stats.rss_peak_kib = ingest.rss_kib()
            if protocol == 'tcp_json':
                _serve_valid(port, published, rng, stats)  # warm-up: the first frame works
                _tcp_attacks(port, n, published, rng, stats, ingest)
            else:
                _udp_attacks(port, n, published, rng, stats, ingest)
            time.sleep(0.3)
            stats.rss_end_kib = ingest.rss_kib()
            stats.rss_peak_kib = max(stats.rss_peak_kib, stats.rss_end_kib)
            stats.alive = ingest.alive()
            stats.published = len(published.messages)
            stats.published_invalid = published.invalid()
        finally:
            if observer is not None:
                observer.close()
            stats.exit_code, log = ingest.stop()
    stats.traceback = 'Traceback' in log
    if stats.traceback:
        stats.notes.append('traceback in the node log: ' + log[log.index('Traceback'):][:300])
    return stats


def _describe(s: FuzzStats) -> list[str]:
    kinds = ', '.join(f'{k} {v}' for k, v in sorted(s.inputs.items()))
    lines = [
        f'{s.protocol}: {s.total} malformed inputs ({kinds})',
        f'{s.protocol}: node alive after all of them: {"yes" if s.alive else "NO"}; exit on SIGINT '
        f'{s.exit_code}; traceback in log: {"YES" if s.traceback else "no"}',
        f'{s.protocol}: RSS {s.rss_start_kib / 1024:.1f} MiB at start, peak '
        f'{s.rss_peak_kib / 1024:.1f} MiB, {s.rss_end_kib / 1024:.1f} MiB at the end '
        f'(limit: +{RSS_GROWTH_LIMIT_KIB // 1024} MiB)',
        f'{s.protocol}: blendshapes/raw messages {s.published}, invalid or not sent validly: '
        f'{s.published_invalid}; valid frames after a batch served {s.valid_served}/{s.valid_sent}',
    ]
    if s.protocol == 'tcp_json':
        lines.append(f'tcp_json: every malformed line answered with an error: '
                     f'{s.answered_with_error}; unanswered {len(s.unanswered)}')
        if s.flood:
            lines.append(f'tcp_json: max_clients {MAX_CLIENTS}: {s.flood}; '
                         f'{MAX_CLIENTS} slow clients dropped after {s.slow_dropped_after:.1f} s '
                         f'(client_timeout {CLIENT_TIMEOUT:g} s)')
    lines += [f'{s.protocol}: {note}' for note in (s.unanswered[:5] + s.notes)]
    return lines


@register('ingest_fuzz')
def check_ingest_fuzz(quick: bool, workdir: Path) -> CheckResult:
    n = 300 if quick else 10_000
    results = [fuzz_ingest(protocol, n, workdir, seed=k)
               for k, protocol in enumerate(('tcp_json', 'livelink_udp'))]
    invalid = sum(s.published_invalid for s in results)
    missed = sum(s.valid_sent - s.valid_served for s in results)
    return CheckResult(
        name='ingest_fuzz',
        what=' + '.join(f'{s.total} malformed {s.protocol} inputs' for s in results)
        + ' against a real blendshape_ingest process each',
        survived=all(s.ok for s in results),
        lost=f'{invalid} invalid messages published, {missed} valid frames not served',
        rerun='face-retarget reliability --only ingest_fuzz',
        details=[
            f'node parameters: max_frame_bytes {MAX_FRAME_BYTES}, max_clients {MAX_CLIENTS}, '
            f'client_timeout {CLIENT_TIMEOUT:g} s, answer_wait 0; a valid frame after every '
            f'{BATCH} malformed inputs',
            *[line for s in results for line in _describe(s)],
        ],
    )
