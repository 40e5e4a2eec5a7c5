"""`face-retarget stream` as a user runs it: a committed human bag sent as Live Link UDP to a
socket of this test, and its one-line errors."""

from __future__ import annotations

import socket
import subprocess
import time

import numpy as np
import pytest
from support import BAGS, VENV_BIN

from face_retarget.data.bagio import read_multiarray_topic
from face_retarget.data.livelink import LiveLinkPacket, parse_livelink_packet

pytestmark = pytest.mark.process


def _receive_packets(receiver: socket.socket, proc: subprocess.Popen[str], count: int,
                     deadline_s: float = 120.0) -> tuple[list[LiveLinkPacket], list[float]]:
    """`count` Live Link packets and their arrival times; fails with the sender's stderr if it
    exits first. Waits for the condition, not a fixed time: starting the sender (torch, rclpy
    imports) takes seconds on a loaded machine."""
    packets: list[LiveLinkPacket] = []
    arrivals: list[float] = []
    receiver.settimeout(0.5)
    deadline = time.monotonic() + deadline_s
    while len(packets) < count:
        try:
            data = receiver.recv(4096)
        except TimeoutError:
            if proc.poll() is not None:
                pytest.fail(f'stream exited ({proc.returncode}) after {len(packets)} of {count} '
                            f'packets: {proc.stderr.read() if proc.stderr else ""}')
            assert time.monotonic() < deadline, f'{len(packets)} of {count} packets in {deadline_s} s'
            continue
        packets.append(parse_livelink_packet(data))
        arrivals.append(time.monotonic())
    return packets, arrivals


def test_stream_sends_livelink_udp_at_the_take_rate(tmp_path):
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # Room for the whole take: a test descheduled for a moment must not drop datagrams.
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    receiver.bind(('127.0.0.1', 0))
    bag = BAGS / 'human_alex_rom_3_12s'
    proc = subprocess.Popen(
        [str(VENV_BIN / 'face-retarget'), 'stream', '--bag', str(bag), '--protocol', 'livelink_udp',
         '--port', str(receiver.getsockname()[1]), '--speed', '12'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, frames = read_multiarray_topic(bag, 'blendshapes/raw')
    try:
        packets, arrivals = _receive_packets(receiver, proc, len(frames))
        out, err = proc.communicate(timeout=30)
    finally:
        receiver.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert f'{len(frames)} frames' in out
    assert [p.frame for p in packets] == list(range(len(frames)))
    np.testing.assert_allclose(np.stack([p.blendshapes for p in packets]), frames, atol=1e-6)
    # 12 s of take at 12x: about one second, not as fast as the socket allows.
    assert 0.6 < arrivals[-1] - arrivals[0] < 3.0


def test_stream_errors_are_one_line(tmp_path):
    missing = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'stream', '--csv', str(tmp_path / 'no.csv')],
        capture_output=True, text=True)
    assert missing.returncode == 2 and 'face-retarget stream: error:' in missing.stderr
    assert 'cannot read' in missing.stderr and 'Traceback' not in missing.stderr
    closed = socket.socket()
    closed.bind(('127.0.0.1', 0))
    port = closed.getsockname()[1]  # bound, not listening: connection refused
    bag = BAGS / 'human_alex_rom_3_12s'
    refused = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'stream', '--bag', str(bag), '--port', str(port)],
        capture_output=True, text=True)
    closed.close()
    assert refused.returncode == 2 and f'cannot connect to 127.0.0.1:{port}' in refused.stderr


def test_stream_sends_the_token_with_its_first_frame_and_stops_when_it_is_refused(tmp_path):
    from face_retarget.live.phone_servers import ServerLimits, TcpJsonServer

    token = 'a phone-sized shared secret'
    published, warnings = [], []
    server = TcpJsonServer('127.0.0.1', 0, lambda b: published.append(b) is None,
                           lambda r, t: warnings.append(r), limits=ServerLimits(answer_wait=0.0),
                           token=token.encode())
    right, wrong = tmp_path / 'right', tmp_path / 'wrong'
    right.write_text(token + '\n')
    wrong.write_text('not the shared secret at all\n')
    bag = BAGS / 'human_alex_rom_3_12s'
    try:
        runs = [subprocess.run(
            [str(VENV_BIN / 'face-retarget'), 'stream', '--bag', str(bag), '--speed', '12',
             '--port', str(server.port), '--token-file', str(file)],
            capture_output=True, text=True, timeout=60) for file in (right, wrong)]
    finally:
        server.close()
    served, refused = runs
    assert served.returncode == 0, served.stderr
    assert 'refused 0' in served.stdout and len(published) > 0
    assert refused.returncode == 2 and 'Traceback' not in refused.stderr
    assert 'refused the connection: token missing or wrong' in refused.stderr
    assert warnings == ['bad_token']
    short = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'stream', '--bag', str(bag), '--token', 'short'],
        capture_output=True, text=True)
    assert short.returncode == 2 and 'the token from --token is 5 bytes' in short.stderr
