"""The tcp_json server and the Live Link UDP receiver on real loopback sockets, without ROS:
answers, refusals and every limit against hostile clients."""

from __future__ import annotations

import json
import queue
import socket
import threading
import time

import numpy as np
import pytest
from support.sockets import LineClient

from face_retarget.data.livelink import encode_livelink_packet
from face_retarget.face import arkit
from face_retarget.live.ingest import ClientFilter, encode_json_frame
from face_retarget.live.listening import ListenError
from face_retarget.live.livelink_udp import LiveLinkUdpReceiver
from face_retarget.live.phone_servers import (
    NO_COMMANDS_NOTE,
    ServerLimits,
    TcpJsonServer,
)
from face_retarget.testing.observer import wait_until


class Graph:
    """What blendshape_ingest's server talks to: frames published (with times) and warnings;
    with `solve`, a thread answering each published frame with commands computed from it, as
    the optimiser would."""

    def __init__(self, solve: bool = False) -> None:
        self.published: list[tuple[float, np.ndarray]] = []
        self.warnings: list[tuple[str, str]] = []
        self.server: TcpJsonServer | None = None
        self._frames: queue.Queue[np.ndarray | None] = queue.Queue()
        self._solver = threading.Thread(target=self._solve, daemon=True) if solve else None

    def publish(self, blendshapes: np.ndarray) -> bool:
        self.published.append((time.monotonic(), blendshapes))
        self._frames.put(blendshapes)
        return True

    def warn(self, reason: str, text: str) -> None:
        self.warnings.append((reason, text))

    def reasons(self) -> list[str]:
        return [reason for reason, _ in self.warnings]

    def serve(self, **kwargs) -> TcpJsonServer:
        self.server = TcpJsonServer('127.0.0.1', 0, self.publish, self.warn, **kwargs)
        if self._solver is not None:
            self._solver.start()
        return self.server

    def _solve(self) -> None:
        while (frame := self._frames.get()) is not None:
            self.server.update_commands(commands_for(frame))

    def close(self) -> None:
        self._frames.put(None)
        if self.server is not None:
            self.server.close()


def commands_for(frame: np.ndarray) -> list[float]:
    """The stand-in solver: commands a test can recompute from the frame."""
    return [round(float(v) * 200) for v in frame[:4]]


def frame(t: float, value: float = 0.2) -> bytes:
    shapes = np.full(52, value)
    shapes[0] = (t % 1.0)  # each frame different, so its answer says which frame it was
    return encode_json_frame(t, shapes)


@pytest.fixture
def graph():
    graphs: list[Graph] = []

    def make(solve: bool = False) -> Graph:
        graphs.append(Graph(solve))
        return graphs[-1]

    yield make
    for g in graphs:
        g.close()


def test_a_paced_client_gets_the_commands_of_each_frame_and_a_stream_is_answered_in_order(graph):
    g = graph(solve=True)
    server = g.serve(limits=ServerLimits(answer_wait=5.0))
    server.update_commands([0.0] * 4)  # the graph is running (else: answered at once, null)
    phone = LineClient(server.port)
    for k in range(10):  # the paper's app: next frame only once answered
        t = 100.0 + k * 0.07
        phone.send(frame(t))
        answer = phone.answer()
        assert answer['ack'] == t
        assert answer['commands'] == commands_for(g.published[-1][1])
    streamer = LineClient(server.port)
    times = [200.0 + k * 0.01 for k in range(40)]
    streamer.send(b''.join(frame(t) for t in times))  # 60 Hz without waiting: no backlog
    answers = streamer.answers(len(times))
    assert [a['ack'] for a in answers] == times
    assert all(a['commands'] is not None for a in answers)
    assert server.accepted == 50 and g.warnings == []


def test_before_any_commands_a_frame_is_answered_at_once_with_a_note(graph):
    g = graph()
    server = g.serve(limits=ServerLimits(answer_wait=60.0))  # waiting would fail the test
    phone = LineClient(server.port)
    phone.send(frame(1.5))
    assert phone.answer(timeout=20.0) == {'ack': 1.5, 'commands': None, 'note': NO_COMMANDS_NOTE}
    assert len(g.published) == 1


def test_without_new_commands_the_latest_ones_answer_after_answer_wait(graph):
    g = graph()
    server = g.serve(limits=ServerLimits(answer_wait=0.3))
    server.update_commands([1.0, 2.4, 3.6])
    phone = LineClient(server.port)
    sent = time.monotonic()
    phone.send(frame(2.0))
    answer = phone.answer()
    assert time.monotonic() - sent >= 0.3
    assert answer == {'ack': 2.0, 'commands': [1, 2, 4]}
    server.limits.answer_wait = 0.0  # changed while running: the next frame does not wait
    phone.send(frame(3.0))
    assert phone.answer() == {'ack': 3.0, 'commands': [1, 2, 4]}


def test_a_mediapipe_frame_in_its_own_names_and_order_is_published_with_tongue_out_zero(graph):
    g = graph(solve=True)
    server = g.serve(limits=ServerLimits(answer_wait=5.0))
    server.update_commands([0.0] * 4)
    phone = LineClient(server.port)
    # FaceLandmarker's 52 categories, in its order: `_neutral` first, no tongueOut.
    values = {name: round(0.01 * (k + 1), 2) for k, name in enumerate(arkit.MEDIAPIPE_NAMES)}
    line = '{"t": 4.25, "blendshapes": {' + ', '.join(
        f'"{name}": {value}' for name, value in values.items()) + '}}\n'
    phone.send(line.encode())
    answer = phone.answer()
    assert 'error' not in answer and answer['ack'] == 4.25
    assert len(g.published) == 1 and g.warnings == []
    published = g.published[0][1]
    assert published[arkit.blendshape_index('tongueOut')] == 0.0
    for name, value in values.items():
        if name != '_neutral':
            assert published[arkit.blendshape_index(name)] == pytest.approx(value)


def test_refused_frames_are_answered_with_the_reason_and_never_published(graph):
    g = graph()
    server = g.serve()
    phone = LineClient(server.port)
    shapes = arkit.to_mapping(np.full(52, 0.1))
    shapes['jawOpen'] = float('nan')
    phone.send(b'{"t": 7.5, "blendshapes": {"noSuchShape": 0.1}}\n'
               b'this is not json\n'
               + json.dumps({'t': 8.0, 'blendshapes': shapes}).encode() + b'\n'
               b'[1, 2]\n')
    answers = phone.answers(4)
    assert [a['ack'] for a in answers] == [7.5, None, 8.0, None]
    assert all(a['commands'] is None and a['error'] for a in answers)
    assert 'noSuchShape' in answers[0]['error']
    assert g.published == []
    assert g.reasons() == ['unknown_name', 'not_json', 'not_finite', 'bad_frame']
    assert all(f'127.0.0.1:{phone.sock.getsockname()[1]}' in text for _, text in g.warnings)
    phone.send(frame(9.0))  # the connection goes on
    assert phone.answer()['ack'] == 9.0 and len(g.published) == 1


def test_an_oversized_line_is_refused_once_and_skipped_without_buffering_it(graph):
    g = graph()
    server = g.serve(limits=ServerLimits(max_frame_bytes=4096))
    phone = LineClient(server.port)
    for _ in range(16):
        phone.send(b'x' * 4096)  # 64 KiB without a newline
    phone.send(b'\n' + frame(4.0))
    first, second = phone.answers(2)
    assert first['ack'] is None and 'limit of 4096 bytes' in first['error']
    assert second['ack'] == 4.0 and 'error' not in second
    assert g.reasons() == ['oversized'] and len(g.published) == 1


def test_clients_over_max_clients_are_closed_at_once_and_a_freed_slot_is_reused(graph):
    g = graph()
    server = g.serve(limits=ServerLimits(max_clients=2, answer_wait=0.0))
    first, second = LineClient(server.port), LineClient(server.port)
    for k, phone in enumerate((first, second)):
        phone.send(frame(float(k)))
        assert phone.answer()['ack'] == float(k)  # both hold a slot
    third = LineClient(server.port)
    assert third.closed_by_server() == b''  # closed unanswered
    assert g.reasons() == ['too_many_clients']
    assert 'max_clients (2) connections open' in g.warnings[0][1]
    first.close()
    assert wait_until(lambda: len(server.open_connections()) == 1, 10)
    fourth = LineClient(server.port)
    fourth.send(frame(4.0))
    assert fourth.answer()['ack'] == 4.0


def test_client_timeout_drops_a_client_trickling_a_line_it_never_finishes(graph):
    g = graph()
    server = g.serve(limits=ServerLimits(client_timeout=0.5, answer_wait=0.0))
    honest = LineClient(server.port)
    slow = LineClient(server.port)
    connected = time.monotonic()
    slow.closed_while_sending(b'{')   # one byte every 50 ms, never a newline
    assert time.monotonic() - connected >= 0.5
    assert g.reasons() == ['client_timeout'] and 'no complete line for 0.5 s' in g.warnings[0][1]
    honest.send(frame(1.0))  # not the honest client's problem: it is still served
    assert honest.answer()['ack'] == 1.0


def test_clients_not_allowed_are_closed_unanswered_and_the_filter_can_change(graph):
    g = graph()
    server = g.serve(allowed=ClientFilter(['127.0.0.2/32']), limits=ServerLimits(answer_wait=0.0))
    stranger = LineClient(server.port)
    stranger.send(frame(1.0))
    assert stranger.closed_by_server() == b''
    phone = LineClient(server.port, source='127.0.0.2')
    phone.send(frame(2.0))
    assert phone.answer()['ack'] == 2.0
    assert g.reasons() == ['not_allowed'] and len(g.published) == 1
    server.allowed = ClientFilter([''])  # everyone, from now on
    again = LineClient(server.port)
    again.send(frame(3.0))
    assert again.answer()['ack'] == 3.0


def test_unanswered_frames_are_bounded_per_connection(graph):
    g = graph()
    server = g.serve(limits=ServerLimits(answer_wait=0.5), max_pending=2)
    server.update_commands([5.0])  # no new commands come: each frame waits its answer_wait
    phone = LineClient(server.port)
    times = [float(k) for k in range(6)]
    phone.send(b''.join(frame(t) for t in times))
    assert [a['ack'] for a in phone.answers(len(times), timeout=30.0)] == times
    published = [t for t, _ in g.published]
    # Two frames wait, the third is read and published, then reading stops until the first
    # answer is due: the fourth frame cannot be published before that.
    assert published[3] - published[0] >= 0.5 - 0.01


def test_close_ends_every_thread_and_connection(graph):
    before = set(threading.enumerate())
    g = graph()
    server = g.serve()
    phone = LineClient(server.port)
    phone.send(b'{"t": 1')  # a connection in the middle of a line
    assert wait_until(lambda: len(server.open_connections()) == 1, 10)
    server.close()
    phone.closed_by_server()
    assert wait_until(lambda: set(threading.enumerate()) <= before, 10)
    with pytest.raises(ConnectionRefusedError):
        LineClient(server.port)


def test_a_taken_port_is_one_clear_error(graph):
    server = graph().serve()
    with pytest.raises(ListenError, match=rf'cannot listen on 127.0.0.1:{server.port}: '):
        TcpJsonServer('127.0.0.1', server.port, lambda b: True, lambda r, t: None)


def test_livelink_udp_publishes_allowed_faces_and_refuses_the_rest():
    g = Graph()
    receiver = LiveLinkUdpReceiver('127.0.0.1', 0, g.publish, g.warn,
                                   allowed=ClientFilter(['127.0.0.2']))
    phone = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    phone.bind(('127.0.0.2', 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        face = np.linspace(0.0, 1.0, 52)
        packet = encode_livelink_packet(face, frame=3)
        stranger.sendto(packet, ('127.0.0.1', receiver.port))
        phone.sendto(packet[:-10], ('127.0.0.1', receiver.port))  # truncated
        phone.sendto(packet, ('127.0.0.1', receiver.port))
        assert wait_until(lambda: len(g.published) == 1 and len(g.warnings) == 2, 10)
        np.testing.assert_allclose(g.published[0][1], face, atol=1e-6)
        assert sorted(g.reasons()) == ['not_allowed', 'truncated']
        assert receiver.accepted == 1
    finally:
        phone.close()
        stranger.close()
        receiver.close()
