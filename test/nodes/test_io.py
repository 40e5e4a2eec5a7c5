"""The graph's edges in separate processes: blendshape_ingest (Live Link UDP and tcp_json
clients, bad parameters, loopback by default) and the nikola_driver's tcp backend against a
real local TCP server (reconnects, watchdog)."""

from __future__ import annotations

import json
import re
import socket

import numpy as np
import pytest
from support import (
    NodeProcess,
    Pacer,
    TopicRecorder,
    assert_clean_exit,
    node_processes,
    ros_context,
    spin_pause,
    wait_for_subscribers,
)

from face_retarget.data.livelink import encode_livelink_packet, parse_livelink_packet, read_gesichter
from face_retarget.testing.sockets import tcp_sockets

pytestmark = pytest.mark.process

RAW = 'blendshapes/raw'
APPLIED = 'commands/applied'


@pytest.mark.data
@pytest.mark.graph
def test_livelink_udp_ingest_filters_clients_and_bad_packets(ros_domain, tmp_path, shared):
    packets = read_gesichter(shared / 'data' / 'livelink' / 'dao.gesichter')[:40]
    with node_processes(ros_domain, [
        ('blendshape_ingest', {'protocol': 'livelink_udp', 'port': 0,
                               'allowed_clients': ['127.0.0.2']}),
    ], tmp_path) as procs, ros_context(ros_domain) as (node, executor):
        rec = TopicRecorder(node, executor, sensor=[RAW])
        ingest = procs['blendshape_ingest']
        ingest.wait_for_output('listening for livelink_udp')
        port = int(re.search(r'on [\d.]+:(\d+)', ingest.output()).group(1))
        assert rec.wait_for_publishers(20), 'the ingest node never matched our subscription'
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.bind(('127.0.0.1', 0))
        phone = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        phone.bind(('127.0.0.2', 0))
        poison = encode_livelink_packet(np.full(52, 0.77), frame=1)
        for _ in range(3):
            stranger.sendto(poison, ('127.0.0.1', port))       # not allowed
        phone.sendto(poison[:-10], ('127.0.0.1', port))        # truncated
        phone.sendto(poison[:1], ('127.0.0.1', port))          # truncated header
        for packet in packets:
            # One at a time: the best-effort subscription keeps only the newest few messages.
            # Not asserted here: best effort may drop one (counted below).
            before = rec.count(RAW)
            phone.sendto(packet, ('127.0.0.1', port))
            rec.wait_for(RAW, start=before, timeout=1.0)
        stranger.close()
        phone.close()
        got = [m.values for m in rec.messages(RAW)]
        log = ingest.output()
    assert len(packets) * 0.8 <= len(got) <= len(packets)  # best effort may drop, never add
    sent = [parse_livelink_packet(p).blendshapes.astype(np.float32) for p in packets]
    for values in got:
        assert values.shape == (52,)
        assert any(np.array_equal(values, s) for s in sent)
        assert not np.allclose(values, 0.77)
    assert 'client 127.0.0.1 is not in allowed_clients' in log
    assert 'truncated packet' in log


class ControllerServer:
    """The robot controller's side of the tcp backend: newline-delimited JSON frames."""

    def __init__(self, port: int = 0) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(('127.0.0.1', port))
        self.port = self.sock.getsockname()[1]
        self.conn = None
        self.buffer = b''

    def listen(self) -> None:
        self.sock.listen(1)
        self.sock.settimeout(15)

    def accept(self) -> dict:
        self.conn, _ = self.sock.accept()
        self.conn.settimeout(5)
        self.buffer = b''
        return self.read()

    def read(self) -> dict:
        while b'\n' not in self.buffer:
            chunk = self.conn.recv(65536)
            assert chunk, 'driver closed the connection'
            self.buffer += chunk
        line, self.buffer = self.buffer.split(b'\n', 1)
        return json.loads(line)

    def drop(self) -> None:
        self.conn.close()
        self.sock.close()


@pytest.mark.graph
def test_driver_tcp_backend_reconnects_smooths_and_rests(ros_domain, robot, tmp_path):
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS, to_msg

    server = ControllerServer()  # bound, not listening yet: the controller is "down"
    target = robot.make_safe(robot.sample_commands(np.random.default_rng(3), 1)[0])
    with node_processes(ros_domain, [
        ('nikola_driver', {'backend': 'tcp', 'port': server.port, 'control_rate': 50.0,
                           'reconnect_max': 0.4, 'watchdog_timeout': 0.6, 'rest_speed': 5000.0}),
    ], tmp_path) as procs, ros_context(ros_domain) as (node, executor):
        rec = TopicRecorder(node, executor, command=[APPLIED])
        pub = node.create_publisher(Float32MultiArray, 'commands/safe', COMMAND_QOS)
        driver = procs['nikola_driver']
        # Controller down: the driver keeps ticking (the executor never blocks on the link).
        assert rec.wait_for(APPLIED, 21, timeout=20)
        driver.wait_for_output('unreachable')
        server.listen()
        hello = server.accept()
        assert hello['hello'] == 'face_retarget.nikola/1'
        assert hello['actuators'] == list(robot.actuator_names)
        assert wait_for_subscribers(pub, 10, executor)
        # A controller sending commands at 20 Hz (pacing a sender, not waiting for anything).
        pacer = Pacer(20.0, spin_pause(executor))
        for _ in range(12):  # EMA (alpha 0.5) of a repeated command: within 0.1 after 12
            pub.publish(to_msg(target, 'actuators'))
            pacer.wait()
        frames = [server.read() for _ in range(10)]
        seqs = [f['seq'] for f in frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        sent = np.array([f['commands'] for f in frames])
        assert sent.shape[1] == robot.num_actuators and not robot.violations(sent).any()
        assert rec.wait_for(APPLIED, predicate=lambda a: np.array_equal(a, target), timeout=5), \
            'EMA + interpolation converge to a repeated command'
        # Controller restarts: the driver notices and reconnects with backoff.
        server.drop()
        server = ControllerServer(server.port)
        server.listen()
        assert server.accept()['hello'] == 'face_retarget.nikola/1'
        # Watchdog: no command for a while -> the face eases to rest.
        assert rec.wait_until(lambda: np.array_equal(rec.messages(APPLIED)[-1].values, robot.rest),
                              10)
        rest_frame = server.read()
        while not np.array_equal(rest_frame['commands'], robot.rest):
            rest_frame = server.read()
        server.drop()
        assert not robot.violations(rec.values(APPLIED)).any()
        log = driver.output()
    assert 'lost robot controller' in log or log.count('connected to robot controller') >= 2
    assert 'watchdog: no commands, face at rest' in log


@pytest.mark.parametrize('params, message', [
    ({'protocol': 'carrier_pigeon'}, "protocol 'carrier_pigeon' is not one of"),
    ({'port': 70000}, 'Parameter port out of range. Min: 0, Max: 65535'),
])
def test_ingest_refuses_bad_parameters(ros_domain, tmp_path, params, message):
    proc = NodeProcess('blendshape_ingest', ros_domain, params, log_dir=tmp_path)
    code, out = proc.wait(60)
    assert_clean_exit('blendshape_ingest', code, out, expected=1)
    assert message in out, out


def test_ingest_listens_on_loopback_by_default(ros_domain, tmp_path):
    with node_processes(ros_domain, [('blendshape_ingest', {'port': 0})], tmp_path) as procs:
        ingest = procs['blendshape_ingest']
        ingest.wait_for_output('listening for tcp_json')
        match = re.search(r'on ([\d.]+):(\d+)', ingest.output())
        assert match.group(1) == '127.0.0.1'
        listening = [s.local[0] for s in tcp_sockets(int(match.group(2))) if s.state == 'LISTEN']
        assert listening == ['127.0.0.1']  # nothing else


def test_tcp_ingest_closes_clients_not_allowed_and_serves_the_others(ros_domain, tmp_path):
    from face_retarget.live.ingest import encode_json_frame

    with node_processes(ros_domain, [
        ('blendshape_ingest', {'protocol': 'tcp_json', 'port': 0, 'allowed_clients': ['127.0.0.2/32'],
                               'answer_wait': 0.0}),
    ], tmp_path) as procs:
        ingest = procs['blendshape_ingest']
        ingest.wait_for_output('listening for tcp_json')
        port = int(re.search(r'on [\d.]+:(\d+)', ingest.output()).group(1))
        stranger = socket.create_connection(('127.0.0.1', port), timeout=5,
                                            source_address=('127.0.0.1', 0))
        try:
            stranger.sendall(encode_json_frame(1.0, np.full(52, 0.5)))
            reply = stranger.recv(100)
        except ConnectionResetError:  # closed with our frame unread: a reset, not a FIN
            reply = b''
        assert reply == b'', 'a client not allowed is disconnected unanswered'
        stranger.close()
        phone = socket.create_connection(('127.0.0.1', port), timeout=5,
                                         source_address=('127.0.0.2', 0))
        phone.sendall(encode_json_frame(2.0, np.full(52, 0.5)))
        answer = json.loads(phone.makefile().readline())
        phone.close()
        assert answer['ack'] == 2.0 and 'error' not in answer  # accepted (no graph: no commands)
        assert answer['commands'] is None and 'no safe commands yet' in answer['note']
        log = ingest.output()
    assert 'refused connection from 127.0.0.1:' in log and 'not in allowed_clients' in log


def test_tcp_ingest_max_clients_and_a_dropped_clients_slot_is_free_at_once(ros_domain, tmp_path):
    from face_retarget.live.ingest import encode_json_frame

    def answered(sock: socket.socket, t: float) -> bool:
        try:
            sock.sendall(encode_json_frame(t, np.full(52, 0.4)))
            line = sock.makefile().readline()
        except (ConnectionResetError, BrokenPipeError):
            return False
        return bool(line) and json.loads(line)['ack'] == t

    with node_processes(ros_domain, [
        ('blendshape_ingest', {'protocol': 'tcp_json', 'port': 0, 'max_clients': 2,
                               'client_timeout': 0.3, 'answer_wait': 0.0}),
    ], tmp_path) as procs:
        ingest = procs['blendshape_ingest']
        ingest.wait_for_output('listening for tcp_json')
        port = int(re.search(r'on [\d.]+:(\d+)', ingest.output()).group(1))
        first, second = (socket.create_connection(('127.0.0.1', port), timeout=5)
                         for _ in range(2))
        assert answered(first, 1.0) and answered(second, 2.0)
        # Both streaming (a valid frame just now): neither is evicted for a third client.
        third = socket.create_connection(('127.0.0.1', port), timeout=5)
        assert not answered(third, 3.0), 'a third client is refused at max_clients 2'
        third.close()
        clients = [first, second]
        for k in range(5):
            # Both go quiet mid-line: dropped after client_timeout. The moment a client sees
            # the close, its slot must be free for the next one.
            for sock in clients:
                sock.sendall(b'{"t": ')
            for sock in clients:
                assert sock.recv(100) == b''
                sock.close()
            clients = [socket.create_connection(('127.0.0.1', port), timeout=5) for _ in range(2)]
            assert all(answered(sock, 10.0 * k + i) for i, sock in enumerate(clients)), \
                f'round {k}: a freed slot was refused'
        for sock in clients:
            sock.close()
