"""Slow loris against tcp_json: who holds the connection slots, whom a new client evicts, and
the deadlines that free slots held by half-open or silent connections. The slot policy on its
own, then the real server on loopback sockets doing the attack."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest
from support.sockets import LineClient

from face_retarget.live.connection_slots import STREAMING_GAP, Connection, ConnectionSlots
from face_retarget.live.ingest import encode_json_frame
from face_retarget.live.phone_servers import ServerLimits, TcpJsonServer
from face_retarget.testing.waiting import wait_until

HALF_FRAME = b'{"t": 1, "blend'
NO_DEADLINE = 600.0   # seconds: deadlines that cannot fire during a test


def test_a_new_client_evicts_the_connection_longest_without_a_valid_frame():
    slots = ConnectionSlots()
    silent, half, phone = Connection('a:1', 0.0), Connection('b:2', 1.0), Connection('c:3', 2.0)
    phone.last_valid = 9.5
    for c in (silent, half, phone):
        assert slots.admit(c, 3, 2.0).admitted
    newcomer = Connection('d:4', 10.0)
    admission = slots.admit(newcomer, 3, 10.0)
    assert admission.admitted and admission.evicted is silent and silent.evicted.is_set()
    assert sorted(slots.ages(10.0)) == ['b:2', 'c:3', 'd:4']
    slots.release(silent)  # its thread ends later: the slot is the newcomer's, it stays
    assert len(slots.ages(10.0)) == 3
    assert slots.admit(Connection('e:5', 10.5), 3, 10.5).evicted is half
    assert not phone.evicted.is_set()


def test_a_streaming_connection_is_never_evicted_and_when_all_stream_the_newcomer_is_refused():
    slots = ConnectionSlots()
    streams = [Connection(f'p:{k}', 0.0) for k in range(2)]
    for c in streams:
        c.last_valid = 5.0
        slots.admit(c, 2, 0.0)
    refused = slots.admit(Connection('x:9', 5.5), 2, 5.5)
    assert not refused.admitted and refused.evicted is None
    assert [client for client, _ in refused.held] == ['p:0', 'p:1']
    assert not any(c.evicted.is_set() for c in streams)
    # Once a stream pauses past STREAMING_GAP it is idle like any other, and can be evicted.
    later = 5.0 + STREAMING_GAP + 0.1
    assert slots.admit(Connection('x:10', later), 2, later).evicted is streams[0]


class Phone:
    """Frames published and warnings, as blendshape_ingest sees them."""

    def __init__(self) -> None:
        self.published: list[np.ndarray] = []
        self.warnings: list[tuple[str, str]] = []

    def publish(self, blendshapes: np.ndarray) -> bool:
        self.published.append(blendshapes)
        return True

    def warn(self, reason: str, text: str) -> None:
        self.warnings.append((reason, text))

    def reasons(self) -> list[str]:
        return [reason for reason, _ in self.warnings]


@pytest.fixture
def serve():
    servers: list[TcpJsonServer] = []
    clients: list[socket.socket] = []

    def make(phone: Phone, **limits) -> tuple[TcpJsonServer, list[socket.socket]]:
        servers.append(TcpJsonServer('127.0.0.1', 0, phone.publish, phone.warn,
                                     limits=ServerLimits(answer_wait=0.0, **limits)))
        return servers[-1], clients

    yield make
    for s in clients:
        s.close()
    for server in servers:
        server.close()


def _half_open(port: int, clients: list[socket.socket], count: int) -> list[socket.socket]:
    """`count` connections that each send half a frame and then nothing."""
    opened = []
    for _ in range(count):
        s = socket.create_connection(('127.0.0.1', port), timeout=10)
        s.sendall(HALF_FRAME)
        opened.append(s)
    clients.extend(opened)
    return opened


def _frame(t: float) -> bytes:
    return encode_json_frame(t, np.full(52, 0.25))


def test_fifty_half_frames_cannot_lock_out_a_phone_nor_evict_it_while_it_streams(serve):
    g = Phone()
    # Deadlines that cannot fire: only eviction can give the phone a slot.
    server, clients = serve(g, max_clients=8, client_timeout=NO_DEADLINE,
                            first_frame_timeout=NO_DEADLINE, partial_line_timeout=NO_DEADLINE)
    attackers = _half_open(server.port, clients, 50)
    assert wait_until(lambda: g.reasons().count('evicted') == 50 - 8, 20)
    assert len(server.open_connections()) == 8
    phone = LineClient(server.port)
    clients.append(phone.sock)
    phone.send(_frame(1.0))
    assert phone.answer()['ack'] == 1.0
    assert g.reasons().count('evicted') == 50 - 8 + 1 and len(g.published) == 1

    # While the phone streams, 50 more half-open connections evict only each other.
    streaming, stop = [], threading.Event()

    def stream() -> None:
        t = 2.0
        while not stop.is_set():
            phone.send(_frame(t))
            streaming.append(phone.answer()['ack'] == t)
            t += 1.0
            stop.wait(0.02)  # the phone's frame rate

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    try:
        attackers += _half_open(server.port, clients, 50)
        assert wait_until(lambda: g.reasons().count('evicted') == 100 - 8 + 1, 20)
        sent = len(streaming)
        assert wait_until(lambda: len(streaming) >= sent + 3, 10)
    finally:
        stop.set()
        streamer.join(10)
    assert streaming and all(streaming)
    assert not any(f'127.0.0.1:{phone.sock.getsockname()[1]} to make' in text
                   for _, text in g.warnings)  # never evicted
    assert len(server.open_connections()) == 8
    assert all(not g.reasons().count(r) for r in ('first_frame_timeout', 'client_timeout'))


def test_a_connection_without_a_valid_frame_is_dropped_at_first_frame_timeout(serve):
    g = Phone()
    server, _ = serve(g, first_frame_timeout=0.5, client_timeout=NO_DEADLINE,
                      partial_line_timeout=NO_DEADLINE)
    phone, stranger = LineClient(server.port), LineClient(server.port)
    phone.send(_frame(1.0))
    assert phone.answer()['ack'] == 1.0
    stranger.closed_while_sending(b'{"t": 1}\n')   # complete lines, never a valid frame
    assert 'first_frame_timeout' in g.reasons()
    assert any('no valid frame in its first 0.5 s' in text for _, text in g.warnings)
    phone.send(_frame(2.0))  # the phone had its first frame in time: not dropped
    assert phone.answer()['ack'] == 2.0


def test_a_line_left_unfinished_is_dropped_at_partial_line_timeout(serve):
    g = Phone()
    server, _ = serve(g, partial_line_timeout=0.5, client_timeout=NO_DEADLINE,
                      first_frame_timeout=NO_DEADLINE)
    phone = LineClient(server.port)
    phone.send(_frame(1.0) + HALF_FRAME)  # a frame, then half of the next one, then nothing
    assert phone.answer()['ack'] == 1.0
    phone.closed_by_server(timeout=20.0)
    assert g.reasons() == ['partial_line_timeout']
    assert 'a line left unfinished for 0.5 s' in g.warnings[0][1]
    assert len(g.published) == 1
