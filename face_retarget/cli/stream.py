"""`stream`: play a Live Link Face CSV (or a bag of blendshapes/raw) to `blendshape_ingest`.

For people without a phone. Frames go out on the take's own clock (scaled by --speed):
``tcp_json`` like the paper's app (one JSON line per frame, answered with the commands; by
default a frame is sent only once the previous one was answered, frames falling due meanwhile
are skipped, as the app paces itself), or ``livelink_udp`` like Live Link Face.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

import numpy as np

from face_retarget.cli.common import CliError, Subparsers
from face_retarget.data.bagio import read_multiarray_topic
from face_retarget.data.collection import RAW_TOPIC
from face_retarget.data.livelink import encode_livelink_packet, read_livelink_csv
from face_retarget.live.ingest import decode_answers, encode_json_frame
from face_retarget.live.tokens import TOKEN_ENV, TokenError, load_token


def load_take(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """(times from 0 in s, (N, 52) frames) from --csv or --bag."""
    if args.csv:
        recording = read_livelink_csv(args.csv)
        return recording.times, recording.blendshapes
    stamps, frames = read_multiarray_topic(args.bag, RAW_TOPIC)
    if frames.shape[0] == 0:
        raise CliError(f'{args.bag}: no messages on {RAW_TOPIC}')
    if frames.shape[1] != 52:
        raise CliError(f'{args.bag}: {RAW_TOPIC} has {frames.shape[1]} values, expected 52')
    return (stamps - stamps[0]) / 1e9, frames.astype(np.float64)


def schedule(
    times: np.ndarray, frames: np.ndarray, hold_first: float, fps: float = 60.0
) -> tuple[np.ndarray, np.ndarray]:
    """Prepend `hold_first` seconds of the first frame (time to calibrate on a still face)."""
    if hold_first <= 0:
        return times, frames
    n = round(hold_first * fps)
    lead = np.arange(n) / fps
    return (np.concatenate([lead, times + n / fps]),
            np.concatenate([np.repeat(frames[:1], n, axis=0), frames]))


class TcpJsonSender:
    """Frames as tcp_json lines over one connection, counting the answers and their round trips."""

    def __init__(self, host: str, port: int, wait_for_answer: bool, timeout: float,
                 token: str | None = None) -> None:
        self.token = token  # sent with the first frame only
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as exc:
            raise CliError(f'cannot connect to {host}:{port}: {exc.strerror or exc}') from None
        self.sock.setblocking(False)
        self.wait_for_answer = wait_for_answer
        self.outstanding: dict[float, float] = {}  # frame t -> send time
        self.buffer = b''
        self.stats = {'sent': 0, 'skipped': 0, 'answered': 0, 'refused': 0, 'with_commands': 0}
        self.round_trips: list[float] = []
        self.last_error = ''

    def _read_answers(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                raise CliError(f'connection lost: {exc.strerror or exc}') from None
            if not data:
                raise CliError('the ingest node closed the connection')
            answers, self.buffer = decode_answers(self.buffer + data)
            for answer in answers:
                self.stats['answered'] += 1
                ack = answer.get('ack')
                sent = None if ack is None else self.outstanding.pop(ack, None)
                if sent is not None:
                    self.round_trips.append(time.monotonic() - sent)
                if answer.get('error'):
                    self.stats['refused'] += 1
                    self.last_error = answer['error']
                    if 'token' in self.last_error:
                        raise CliError(f'blendshape_ingest refused the connection: {self.last_error}')
                elif answer.get('commands') is not None:
                    self.stats['with_commands'] += 1

    def send(self, t: float, frame: np.ndarray) -> None:
        """Send one frame (skipped while waiting for the previous answer, if asked to wait)."""
        self._read_answers()
        if self.wait_for_answer and self.outstanding:
            self.stats['skipped'] += 1
            return
        self.sock.setblocking(True)
        self.sock.sendall(encode_json_frame(t, frame, self.token))
        self.token = None
        self.sock.setblocking(False)
        self.outstanding[float(t)] = time.monotonic()
        self.stats['sent'] += 1

    def finish(self, timeout: float) -> None:
        """Wait up to `timeout` s for the outstanding answers, then close."""
        deadline = time.monotonic() + timeout
        while self.outstanding and time.monotonic() < deadline:
            self._read_answers()
            time.sleep(0.005)
        self.sock.close()


class UdpSender:
    """Frames as Live Link Face UDP packets (no answers)."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.address = (host, port)
        self.stats = {'sent': 0}
        self.frame = 0

    def send(self, t: float, frame: np.ndarray) -> None:
        """Send one frame as a packet."""
        self.sock.sendto(encode_livelink_packet(frame, frame=self.frame), self.address)
        self.frame += 1
        self.stats['sent'] += 1

    def finish(self, timeout: float) -> None:
        """Close the socket (UDP has nothing to wait for)."""
        self.sock.close()


def _token(args: argparse.Namespace) -> str | None:
    """--token, --token-file or FACE_RETARGET_TOKEN (at most one), checked as the node does."""
    try:
        token = load_token(args.token or '', str(args.token_file or ''))
    except TokenError as exc:
        raise CliError(str(exc).replace('token_file', '--token-file')
                       .replace('the token parameter', '--token')) from None
    if token is not None and args.protocol != 'tcp_json':
        raise CliError('a token is only sent over tcp_json')
    return None if token is None else token.decode()


def cmd_stream(args: argparse.Namespace) -> int:
    """`stream`: play a take to blendshape_ingest in real time."""
    if args.speed <= 0:
        raise CliError('--speed must be positive')
    times, frames = load_take(args)
    times, frames = schedule(times, frames, args.hold_first)
    sender: TcpJsonSender | UdpSender
    if args.protocol == 'tcp_json':
        sender = TcpJsonSender(args.host, args.port, not args.no_wait, args.timeout,
                               _token(args))
    else:
        sender = UdpSender(args.host, args.port)
    start = time.monotonic()
    for t, frame in zip(times, frames):
        time.sleep(max(0.0, start + t / args.speed - time.monotonic()))
        sender.send(float(t), frame)
    sender.finish(args.timeout)
    stats = ', '.join(f'{k} {v}' for k, v in sender.stats.items())
    print(f'{args.protocol} to {args.host}:{args.port}: {len(frames)} frames over '
          f'{times[-1] / args.speed:.1f} s: {stats}')
    if isinstance(sender, TcpJsonSender):
        if sender.round_trips:
            rtt = np.array(sender.round_trips) * 1000
            print(f'  round trip: median {np.median(rtt):.1f} ms, max {rtt.max():.1f} ms')
        if sender.last_error:
            print(f'  last refusal: {sender.last_error}', file=sys.stderr)
    return 0


def register(subparsers: Subparsers) -> None:
    """Add `stream`."""
    p = subparsers.add_parser(
        'stream', help='play a Live Link Face CSV or a raw-blendshape bag to blendshape_ingest')
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument('--csv', type=Path, help='Live Link Face CSV export')
    source.add_argument('--bag', type=Path, help=f'bag with {RAW_TOPIC} (face-retarget import-csv)')
    p.add_argument('--host', default='127.0.0.1', help='blendshape_ingest address')
    p.add_argument('--port', type=int, default=None,
                   help='port (default 5005 for tcp_json, 11111 for livelink_udp)')
    p.add_argument('--protocol', choices=('tcp_json', 'livelink_udp'), default='tcp_json')
    p.add_argument('--speed', type=float, default=1.0, help='playback speed (default 1: real time)')
    p.add_argument('--hold-first', type=float, default=0.0, metavar='SECONDS',
                   help='send the first frame for this long first: a still face to calibrate on')
    p.add_argument('--no-wait', action='store_true',
                   help='tcp_json: send every frame without waiting for the previous answer')
    p.add_argument('--timeout', type=float, default=5.0, help='connect / final answers timeout, s')
    p.add_argument('--token', help='tcp_json: the shared token of blendshape_ingest (visible in '
                   f'the process list: prefer --token-file or {TOKEN_ENV})')
    p.add_argument('--token-file', type=Path, help='tcp_json: a file holding the shared token')
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.port is None:
        args.port = 5005 if args.protocol == 'tcp_json' else 11111
    if not 0 < args.port < 65536:
        raise CliError(f'--port {args.port} is not a port number')
    return cmd_stream(args)
