"""End-to-end response time through the real ROS graph, in separate processes.

The paper's loop: a client sends one frame to `blendshape_ingest` over tcp_json and waits for
the acknowledgement carrying the safe commands computed for it (ingest -> calibration ->
optimiser -> safety_filter -> ingest, every hop a DDS topic). Measured twice:

- *paced*: the next frame leaves only after the answer to the previous one (the paper's app);
- *stream*: frames leave at a steady 60 Hz whatever the answers; each frame's latency is the
  time to its own acknowledgement. Comparing the first and the last third shows a backlog.

The ingest node's `answer_wait` is raised to 1 s here so that an answer always carries commands
produced after its frame arrived, never stale ones that would flatter the figure.
"""

from __future__ import annotations

import collections
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from face_retarget.benchmarks.solver import timing_stats
from face_retarget.live.ingest import decode_answers, encode_json_frame
from face_retarget.testing.observer import ros_context, spin_pause, spin_until
from face_retarget.testing.processes import DomainLock, node_processes
from face_retarget.testing.waiting import wait_until

if TYPE_CHECKING:
    from rclpy.executors import Executor
    from rclpy.node import Node

WARM_UP_FRAMES = 120   # two seconds of the take, sent once before measuring
# calibration's answer to a call before its first frame
NO_FRAMES_YET = 'no blendshape frames received yet'


def _stats_ms(seconds: list[float]) -> dict[str, float]:
    """solver.timing_stats plus the largest; {'n': 0} when no answer came back at all."""
    if not seconds:
        return {'n': 0}
    return timing_stats(seconds) | {'max_ms': 1000.0 * max(seconds)}


class PhoneConnection:
    """One tcp_json client connection with line-buffered reads."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(('127.0.0.1', port), timeout=10)
        self.buffer = b''
        self.answers: collections.deque[dict[str, Any]] = collections.deque()

    def send(self, t: float, frame: np.ndarray) -> None:
        """One frame stamped `t`."""
        self.sock.sendall(encode_json_frame(t, frame))

    def read_answer(self) -> dict[str, Any]:
        """The next answer (blocking)."""
        while not self.answers:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError('blendshape_ingest closed the connection')
            answers, self.buffer = decode_answers(self.buffer + chunk)
            self.answers.extend(answers)
        return self.answers.popleft()

    def close(self) -> None:
        """Close the connection."""
        self.sock.close()


def _calibrate(port: int, neutral: np.ndarray, node: Node, executor: Executor) -> str:
    """Hold the neutral face in front of the graph while calling the calibrate service."""
    from std_srvs.srv import Trigger

    stop = threading.Event()

    def hold() -> None:
        # Answers are drained without waiting for them: before calibration there are no
        # commands, and ingest would hold each answer for its whole `answer_wait`.
        conn = PhoneConnection(port)
        conn.sock.settimeout(0.0)
        t = 0.0
        while not stop.is_set():
            conn.sock.setblocking(True)
            conn.send(t, neutral)
            conn.sock.setblocking(False)
            try:
                while conn.sock.recv(65536):
                    pass
            except (BlockingIOError, InterruptedError):
                pass
            t += 1 / 30
            time.sleep(1 / 30)
        conn.close()

    holder = threading.Thread(target=hold, daemon=True)
    holder.start()
    try:
        client = node.create_client(Trigger, 'calibrate')
        if not spin_until(executor, client.service_is_ready, 20):
            raise RuntimeError('no calibrate service')
        # Calibration refuses a call before its first frame, and only it knows when that
        # has come (its subscription matches ingest's publisher in its own time): ask again
        # while that is the answer.
        answers = []

        def answered() -> bool:
            future = client.call_async(Trigger.Request())
            if not spin_until(executor, future.done, 15):
                raise RuntimeError('calibrate did not answer')
            answers.append(future.result())
            return answers[-1].success or NO_FRAMES_YET not in answers[-1].message

        wait_until(answered, 30, step=0.1, pause=spin_pause(executor))
        result = answers[-1]
        if not result.success:
            raise RuntimeError(f'calibration refused: {result.message}')
        return result.message
    finally:
        stop.set()
        holder.join(5)


def _warm_up(port: int, frames: np.ndarray, timeout: float = 60.0) -> None:
    """Start-up, not response time: wait until answers carry commands (the first solve loads
    the model and compiles the kernel), then run varied frames through once, so that every
    code path (cold and warm starts, the skin-aware phase) has been compiled, and let the
    graph settle."""
    conn = PhoneConnection(port)
    deadline = time.monotonic() + timeout
    try:
        while True:
            if time.monotonic() > deadline:
                raise RuntimeError(f'no commands came back within {timeout:.0f} s of calibration')
            conn.send(0.0, frames[0])
            if conn.read_answer().get('commands') is not None:
                break
            time.sleep(0.05)
    finally:
        conn.close()
    _paced(port, frames)
    time.sleep(0.5)


def _paced(port: int, frames: np.ndarray) -> tuple[list[float], int]:
    conn = PhoneConnection(port)
    latencies, without = [], 0
    try:
        for k, frame in enumerate(frames):
            start = time.perf_counter()
            conn.send(1000.0 + k, frame)
            answer = conn.read_answer()
            latencies.append(time.perf_counter() - start)
            without += answer.get('commands') is None
            time.sleep(max(0.0, 1 / 60 - (time.perf_counter() - start)))
    finally:
        conn.close()
    return latencies, without


def _stream(port: int, frames: np.ndarray, rate: float = 60.0) -> tuple[list[float], int, int]:
    conn = PhoneConnection(port)
    sent: dict[float, float] = {}
    latencies: list[float] = []
    without = [0]
    done = threading.Event()

    def reader() -> None:
        try:
            while len(latencies) < len(frames):
                answer = conn.read_answer()
                at = time.perf_counter()
                ack = answer.get('ack')
                start = None if ack is None else sent.pop(ack, None)
                if start is not None:
                    latencies.append(at - start)
                without[0] += answer.get('commands') is None
        except (OSError, ConnectionError):
            pass
        finally:
            done.set()

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    begin = time.perf_counter()
    for k, frame in enumerate(frames):
        time.sleep(max(0.0, begin + k / rate - time.perf_counter()))
        t = 2000.0 + k
        sent[t] = time.perf_counter()
        conn.send(t, frame)
    done.wait(10)
    conn.close()
    return latencies, without[0], len(frames)


def measure_end_to_end(
    model: str | Path,
    neutral: np.ndarray,
    frames: np.ndarray,
    *,
    optimiser_params: dict[str, Any] | None = None,
    log_dir: str | Path | None = None,
    then: Callable[[int, Callable[[], PhoneConnection]], Any] | None = None,
    face_params: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Start the graph on a private domain, calibrate, then time paced and 60 Hz frames.

    `neutral` is a raw neutral face (52,), `frames` raw frames (N, 52) sent in order: the
    first WARM_UP_FRAMES warm the graph up, the rest are measured (half paced, half streamed).
    `then(domain_id, connect)` measures more on the same graph afterwards (the live face);
    its result is the result's 'then'. `face_params` are the virtual_face node's parameters
    (e.g. another `sim_parameters` file: a face with other dynamics).
    """
    if len(frames) < WARM_UP_FRAMES + 4:
        raise ValueError(f'need at least {WARM_UP_FRAMES + 4} frames, got {len(frames)}')
    lock = DomainLock()
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix='face_retarget_e2e_'))
    params = {'model': str(model), 'torch_threads': 1} | dict(optimiser_params or {})
    specs: list[tuple[str, dict[str, object]]] = [
        ('blendshape_ingest', {'protocol': 'tcp_json', 'port': 0, 'answer_wait': 1.0}),
        ('calibration', {}),
        ('optimiser', params),
        ('safety_filter', {}),
        ('nikola_driver', {'backend': 'sim'}),
        ('virtual_face', dict(face_params or {})),
    ]
    try:
        with node_processes(lock.domain_id, specs, log_dir) as procs, \
                ros_context(lock.domain_id) as (node, executor):
            ingest = procs['blendshape_ingest']
            ingest.wait_for_output('listening for tcp_json', timeout=30)
            said = re.search(r'listening for tcp_json on [\d.]+:(\d+)', ingest.output())
            if said is None:
                raise RuntimeError('blendshape_ingest did not print the port it listens on')
            port = int(said.group(1))
            _calibrate(port, neutral, node, executor)
            half = len(frames) // 2
            _warm_up(port, frames)
            paced, paced_none = _paced(port, frames[:half])
            stream, stream_none, stream_sent = _stream(port, frames[half:])
            more = None if then is None else then(lock.domain_id, lambda: PhoneConnection(port))
    finally:
        lock.release()
    third = max(1, len(stream) // 3)
    return {
        'status': 'measured',
        'optimiser': {k: v for k, v in params.items() if k != 'model'},
        'paced': _stats_ms(paced) | {'without_commands': paced_none},
        'stream': _stats_ms(stream) | {'without_commands': stream_none, 'sent': stream_sent,
                                       'rate_hz': 60.0},
        'stream_first_third': _stats_ms(stream[:third]),
        'stream_last_third': _stats_ms(stream[-third:]),
        'then': more,
    }


def describe(result: dict[str, Any]) -> str:
    """One line for a measure_end_to_end result."""
    paced, stream = result['paced'], result['stream']
    return (
        f'paced (answer before next frame): median {paced["median_ms"]:.1f} ms, p99 '
        f'{paced["p99_ms"]:.1f} ms over {paced["n"]} frames; 60 Hz stream: median '
        f'{stream["median_ms"]:.1f} ms, p99 {stream["p99_ms"]:.1f} ms over {stream["n"]} of '
        f'{stream["sent"]} frames (first third median {result["stream_first_third"]["median_ms"]:.1f}'
        f' ms, last third {result["stream_last_third"]["median_ms"]:.1f} ms)'
    )


@contextmanager
def busy_processes(n: int) -> Iterator[None]:
    """`n` processes spinning on the CPU for the duration: other work on a shared machine."""
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def bench_end_to_end(model: str | Path, human_csv: str | Path, methods: list[str],
                     quick: bool = False, loaded_methods: Sequence[str] = (),
                     busy: int = 0,
                     live_face: Callable[[str, int, Callable[[], PhoneConnection]], Any] | None = None,
                     face_params: dict[str, Any] | None = None) -> dict[str, Any]:
    """measure_end_to_end once per optimiser method, driven by a Live Link Face take: its
    calibration frames give the neutral, then its frames from 2 s on are sent in order.

    `loaded_methods` are measured once more while `busy` processes spin on the CPU, to show
    how the response holds up when the machine is not quiet (reported, not a goal).
    `live_face(method, domain_id, connect)` measures the face on each method's graph;
    `face_params` go to its virtual_face node."""
    from face_retarget.data.livelink import read_livelink_csv
    from face_retarget.live.calibration import take_neutral

    rec = read_livelink_csv(human_csv)
    neutral = take_neutral(rec.times, rec.blendshapes)
    first = int(np.searchsorted(rec.times, 2.0))
    count = WARM_UP_FRAMES + (120 if quick else 1200)
    frames = rec.blendshapes[first:first + count]

    def measure_each(names: Sequence[str], with_face: bool) -> dict[str, dict[str, Any]]:
        def then(m: str) -> Callable[[int, Callable[[], PhoneConnection]], Any] | None:
            if live_face is None or not with_face:
                return None
            return lambda domain, connect: live_face(m, domain, connect)
        return {m: measure_end_to_end(model, neutral, frames, optimiser_params={'method': m},
                                      then=then(m), face_params=face_params)
                for m in names}

    runs = measure_each(methods, with_face=True)
    loaded = {}
    if loaded_methods and busy > 0:
        with busy_processes(busy):
            loaded = measure_each(loaded_methods, with_face=False)
    return {'status': ' | '.join(f'optimiser method {m}: {describe(r)}' for m, r in runs.items()),
            'runs': runs, 'loaded': {'busy_processes': busy, 'runs': loaded}}
