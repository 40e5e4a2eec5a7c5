"""The whole live graph as processes, and a phone streaming a take to it over tcp_json.

`running_graph` starts every node of the live path on a private domain (the optimiser with a
small real model file), an observer recording what the nodes publish, and a `Phone` that
streams frames at 60 Hz without waiting for answers (as the paper's app does when it streams),
timing each frame to its answer and checking every answer's commands are safe. It holds the
first frame still and calls `calibrate`, so commands flow before the caller starts.
"""

from __future__ import annotations

import re
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_retarget.face.robot import RobotDescription, load_robot
from face_retarget.live.ingest import decode_answers, encode_json_frame
from face_retarget.reliability.optimiser_restart import model_file
from face_retarget.testing.observer import GraphObserver, TopicRecorder
from face_retarget.testing.processes import NodeProcess
from face_retarget.testing.waiting import Pacer, wait_until

SENSOR_TOPICS = ('blendshapes/raw', 'blendshapes/target', 'blendshapes/observed')
COMMAND_TOPICS = ('commands/solved', 'commands/safe', 'commands/applied')
PHONE_RATE = 60.0
ANSWER_WAIT = 1.0   # ingest waits this long for fresh commands: an answer at it is late


@dataclass
class PhoneLog:
    """What the phone saw: per answered frame (send time, response time), and problems."""

    sent: int = 0
    answered: int = 0
    with_commands: int = 0
    responses: list[tuple[float, float]] = field(default_factory=list)  # (sent at, seconds)
    unsafe_answers: int = 0
    problems: list[str] = field(default_factory=list)


class Phone:
    """A tcp_json client streaming frames at PHONE_RATE in one thread, reading in another."""

    def __init__(self, port: int, frames: np.ndarray, robot: RobotDescription) -> None:
        self.frames, self.robot = frames, robot
        self.hold = True            # send frames[0] only (a still face to calibrate on)
        self.log = PhoneLog()
        self.sock = socket.create_connection(('127.0.0.1', port), timeout=10)
        self._sent_at: dict[float, float] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._send, self._read)]
        for thread in self._threads:
            thread.start()

    def _send(self) -> None:
        pacer, k = Pacer(PHONE_RATE), 0
        while not self._stop.is_set():
            frame = self.frames[0 if self.hold else k % len(self.frames)]
            t = round(k / PHONE_RATE, 6)
            with self._lock:
                self._sent_at[t] = time.monotonic()
            try:
                self.sock.sendall(encode_json_frame(t, frame))
            except OSError as exc:
                self._problem(f'send failed: {exc}')
                return
            self.log.sent += 1
            k += 1
            pacer.wait()

    def _read(self) -> None:
        buffer = b''
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as exc:
                if not self._stop.is_set():
                    self._problem(f'connection lost: {exc}')
                return
            if not data:
                if not self._stop.is_set():
                    self._problem('blendshape_ingest closed the connection')
                return
            now = time.monotonic()
            answers, buffer = decode_answers(buffer + data)
            for answer in answers:
                self._check(answer, now)

    def _check(self, answer: dict[str, object], now: float) -> None:
        ack = answer.get('ack')
        with self._lock:
            sent = self._sent_at.pop(ack, None) if isinstance(ack, float) else None
        if sent is None or answer.get('error'):
            self._problem(f'answer not matching a frame sent: {str(answer)[:200]}')
            return
        self.log.answered += 1
        commands = answer.get('commands')
        if commands is None:
            return
        values = np.asarray(commands, dtype=np.float64)
        if values.shape != (self.robot.num_actuators,) or self.robot.violations(values).any():
            self.log.unsafe_answers += 1
            self._problem(f'unsafe commands in an answer: {str(commands)[:200]}')
        self.log.with_commands += 1
        self.log.responses.append((sent, now - sent))

    def _problem(self, text: str) -> None:
        if len(self.log.problems) < 5:
            self.log.problems.append(text)

    def close(self) -> None:
        """Stop sending and reading, close the connection."""
        self._stop.set()
        for thread in self._threads:
            thread.join(5)
        self.sock.close()


@dataclass
class Graph:
    """The running graph: its processes, the observer, the recorder of every topic, a phone."""

    nodes: dict[str, NodeProcess]
    observer: GraphObserver
    recorder: TopicRecorder
    phone: Phone
    robot: RobotDescription


def _calibrate(graph: Graph) -> None:
    """Hold the first frame, call `calibrate` until it succeeds, then stream the take."""
    from std_srvs.srv import Trigger

    client = graph.observer.node.create_client(Trigger, 'calibrate')
    if not wait_until(client.service_is_ready, 30):
        raise RuntimeError('no calibrate service')
    for _ in range(10):
        future = client.call_async(Trigger.Request())
        if wait_until(future.done, 30) and future.result() is not None \
                and future.result().success:
            break
    else:
        raise RuntimeError('calibration never succeeded: ' + graph.nodes['calibration'].output()[-500:])
    graph.phone.hold = False
    if not wait_until(lambda: graph.phone.log.with_commands > 0, 60):
        raise RuntimeError('no commands answered after calibration: '
                           + graph.nodes['optimiser'].output()[-800:])


@contextmanager
def running_graph(domain_id: int, workdir: Path, frames: np.ndarray) -> Iterator[Graph]:
    """Every node of the live path, calibrated, with a phone streaming `frames` (looped)."""
    robot = load_robot()
    model = model_file(workdir / 'model.pt')
    specs: dict[str, dict[str, object]] = {
        'blendshape_ingest': {'port': 0, 'answer_wait': ANSWER_WAIT},
        'calibration': {},
        'optimiser': {'model': str(model), 'steps': 20, 'torch_threads': 1},
        'safety_filter': {},
        'nikola_driver': {},
        'virtual_face': {},
        'face_view': {'port': 0, 'model': str(model)},
    }
    nodes: dict[str, NodeProcess] = {}
    observer = phone = None
    try:
        for name, params in specs.items():
            nodes[name] = NodeProcess(name, domain_id, params, log_dir=workdir)
        out = nodes['blendshape_ingest'].wait_for_output('listening for tcp_json', timeout=60)
        match = re.search(r'on [\d.]+:(\d+)', out)
        assert match is not None
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        recorder = observer.recorder(sensor=SENSOR_TOPICS, command=COMMAND_TOPICS)
        phone = Phone(int(match.group(1)), frames, robot)
        graph = Graph(nodes, observer, recorder, phone, robot)
        if not recorder.wait_for_publishers(60):
            raise RuntimeError('the graph never connected: ' + ', '.join(
                t for t, s in recorder.subscriptions.items() if s.get_publisher_count() == 0))
        _calibrate(graph)
        yield graph
    finally:
        if phone is not None:
            phone.close()
        if observer is not None:
            observer.close()
        for node in nodes.values():
            node.stop()


def node_problems(graph: Graph) -> list[str]:
    """Nodes that died, and error lines or tracebacks in any node's log so far."""
    problems = []
    for name, node in graph.nodes.items():
        if not node.alive():
            problems.append(f'{name} died')
        log = node.output()
        errors = [line for line in log.splitlines() if '[ERROR]' in line or 'Traceback' in line]
        if errors:
            problems.append(f'{name}: {len(errors)} error lines, first: {errors[0][:200]}')
    return problems
