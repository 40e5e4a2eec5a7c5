"""Broken links: the robot controller killed and restarted, the optimiser killed and restarted,
commands stopping (watchdog). Everything must recover by itself, in real processes.

A phone disconnecting mid-frame is part of `ingest_fuzz` (half a line, close, next connection
served).
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from face_retarget.face.robot import load_robot
from face_retarget.live.smoothing import DriverSettings
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.observer import GraphObserver, wait_until
from face_retarget.testing.processes import NodeProcess, ros_domain


class _Applied:
    """commands/applied (or any command topic) with arrival times."""

    def __init__(self, observer: GraphObserver, topic: str = 'commands/applied') -> None:
        from std_msgs.msg import Float32MultiArray

        from face_retarget.nodes.common import COMMAND_QOS

        self.messages: list[tuple[float, np.ndarray]] = []
        self._lock = threading.Lock()
        self.sub = observer.node.create_subscription(
            Float32MultiArray, topic, self._on, COMMAND_QOS)

    def _on(self, msg) -> None:
        with self._lock:
            self.messages.append((time.monotonic(), np.asarray(msg.data, dtype=np.float64)))

    def since(self, t: float) -> list[np.ndarray]:
        with self._lock:
            return [m for s, m in self.messages if s >= t]

    def first_arrival(self, t: float, predicate) -> float | None:
        """Arrival time of the first message at or after `t` that satisfies `predicate`."""
        with self._lock:
            return next((s for s, m in self.messages if s >= t and predicate(m)), None)

    def all(self) -> np.ndarray:
        with self._lock:
            return np.stack([m for _, m in self.messages]) if self.messages else np.zeros((0, 0))


def _publisher(observer: GraphObserver, topic: str, qos=None):
    from std_msgs.msg import Float32MultiArray

    from face_retarget.nodes.common import COMMAND_QOS

    return observer.node.create_publisher(Float32MultiArray, topic, qos or COMMAND_QOS)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class _Controller:
    """The fake controller process (`fake_controller`), started and SIGKILLed on one port."""

    def __init__(self, port: int, log: Path) -> None:
        self.port, self.log = port, log
        self.proc: subprocess.Popen | None = None

    def lines(self) -> list[dict]:
        if not self.log.exists():
            return []
        out = []
        for line in self.log.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass  # the last line may be half-written when we read
        return out

    def start(self) -> float:
        """Start it; returns the monotonic time it was listening."""
        before = len(self.lines())
        self.proc = subprocess.Popen([sys.executable, '-m', 'face_retarget.reliability.fake_controller',
                                      str(self.port), str(self.log)])
        if not wait_until(lambda: any('listening' in x for x in self.lines()[before:]), 30):
            raise RuntimeError('fake controller did not start')
        return time.monotonic()

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()


@register('robot_link_restart')
def check_robot_link_restart(quick: bool, workdir: Path) -> CheckResult:
    restarts = 2 if quick else 8
    robot = load_robot()
    rng = np.random.default_rng(2)
    controller = _Controller(_free_port(), workdir / 'controller.jsonl')
    reconnects: list[float] = []
    outages: list[tuple[float, float]] = []   # wall clock: kill .. driver's hello again
    flowing_during_outage: list[int] = []
    notes: list[str] = []
    with ros_domain() as domain_id:
        controller.start()
        driver = NodeProcess('nikola_driver', domain_id,
                      {'backend': 'tcp', 'port': controller.port, 'control_rate': 50.0,
                       'reconnect_max': 0.5, 'watchdog_timeout': 30.0}, log_dir=workdir)
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        try:
            applied = _Applied(observer)
            safe = _publisher(observer, 'commands/safe')
            from face_retarget.nodes.common import to_msg

            stop = threading.Event()

            def feed() -> None:  # a changing stream of commands, as the optimiser would send
                while not stop.is_set():
                    target = robot.make_safe(robot.sample_commands(rng, 1)[0])
                    safe.publish(to_msg(target, 'actuators'))
                    time.sleep(0.1)

            if not wait_until(lambda: any('hello' in x for x in controller.lines()), 30):
                raise RuntimeError('driver never connected: ' + driver.output()[-500:])
            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            for k in range(restarts):
                time.sleep(float(rng.uniform(0.3, 1.0)))   # connected and streaming
                controller.kill()
                down, down_wall = time.monotonic(), time.time()
                time.sleep(float(rng.uniform(0.3, 1.5)))   # controller down
                flowing_during_outage.append(len(applied.since(down)))
                hellos = sum('hello' in x for x in controller.lines())
                listening = controller.start()
                if wait_until(lambda h=hellos: sum('hello' in x for x in controller.lines()) > h, 20):
                    reconnects.append(time.monotonic() - listening)
                    outages.append((down_wall, time.time()))
                else:
                    notes.append(f'restart {k}: driver did not reconnect within 20 s')
            frames_before = len([x for x in controller.lines() if 'seq' in x])
            if not wait_until(lambda: len([x for x in controller.lines() if 'seq' in x])
                              > frames_before + 10, 10):
                notes.append('no frames after the last restart')
            stop.set()
            feeder.join()
        finally:
            observer.close()
            code, log = driver.stop()
            controller.kill()
    frames = [x for x in controller.lines() if 'seq' in x]
    sent = np.array([f['commands'] for f in frames], dtype=np.float64)
    seqs = [f['seq'] for f in frames]
    unsafe = int(robot.violations(sent).sum()) if len(sent) else 0
    ints = all(isinstance(c, int) for f in frames for c in f['commands'])
    if unsafe or not ints:
        notes.append(f'{unsafe} unsafe frames; all integers: {ints}')
    if seqs != sorted(seqs) or len(set(seqs)) != len(seqs):
        notes.append('frame seq not strictly increasing across reconnects')
    if code != 0 or 'Traceback' in log:
        notes.append(f'driver exit {code}' + (' with a traceback' if 'Traceback' in log else ''))
    if min(flowing_during_outage, default=1) == 0:
        notes.append('commands/applied stopped while the controller was down')
    gaps = int(sum(b - a - 1 for a, b in zip(seqs, seqs[1:])))
    # Every tick missing at the controller must fall in an outage (kill .. reconnected).
    unexplained = sum(
        b['seq'] - a['seq'] - 1 for a, b in zip(frames, frames[1:])
        if b['seq'] - a['seq'] > 1 and not any(a['t'] <= end and b['t'] >= start
                                               for start, end in outages))
    if unexplained:
        notes.append(f'{unexplained} ticks missing outside any outage')
    return CheckResult(
        name='robot_link_restart',
        what=f'robot controller (a TCP server process) SIGKILLed and restarted {restarts} times '
             'under a stream of commands',
        survived=len(reconnects) == restarts and not notes,
        lost=f'{gaps} ticks not delivered, all while the controller was down or reconnecting '
             f'(newest-wins by design); {unexplained} outside an outage',
        rerun='face-retarget reliability --only robot_link_restart',
        details=[
            'driver: backend tcp, control_rate 50, reconnect_max 0.5 s; the controller process '
            'logs every line it receives',
            f'reconnected after every restart: {len(reconnects)}/{restarts}; time from the '
            f'controller listening to the driver\'s hello: mean {np.mean(reconnects or [0]):.2f} s, '
            f'max {max(reconnects, default=0):.2f} s',
            f'commands/applied kept flowing while the controller was down: '
            f'{min(flowing_during_outage, default=0)}..{max(flowing_during_outage, default=0)} '
            'messages per outage',
            f'{len(frames)} frames received by the controllers, {unsafe} unsafe, seq strictly '
            'increasing across reconnects',
            *notes,
        ],
    )


def _model_file(path: Path) -> Path:
    """A small real model file (untrained weights suffice: this is about the link)."""
    import torch

    from face_retarget.face.sim import make_virtual_face
    from face_retarget.method.model import ModelBundle, SurrogateMLP, save_model

    robot = load_robot()
    torch.manual_seed(0)
    default = make_virtual_face(robot, seed=0).expected(robot.rest[None])[0]
    save_model(path, ModelBundle(SurrogateMLP(robot.num_actuators, hidden=32, depth=2).eval(),
                                 robot, np.asarray(default)))
    return path


@register('optimiser_restart')
def check_optimiser_restart(quick: bool, workdir: Path) -> CheckResult:
    restarts = 1 if quick else 3
    robot = load_robot()
    model = _model_file(workdir / 'model.pt')
    params = {'model': str(model), 'steps': 20, 'warm_threshold': 0.0, 'torch_threads': 1}
    recover: list[float] = []
    notes: list[str] = []
    with ros_domain() as domain_id:
        safety = NodeProcess('safety_filter', domain_id, {}, log_dir=workdir)
        optimiser = NodeProcess('optimiser', domain_id, params, log_dir=workdir)
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        try:
            from face_retarget.nodes.common import SENSOR_QOS, to_msg

            out = _Applied(observer, 'commands/safe')
            target = _publisher(observer, 'blendshapes/target', SENSOR_QOS)
            stop = threading.Event()
            rng = np.random.default_rng(3)

            def feed() -> None:  # targets at 20 Hz, as the calibration node sends them
                while not stop.is_set():
                    target.publish(to_msg(rng.uniform(0, 0.5, 52), 'blendshapes'))
                    time.sleep(0.05)

            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            if not wait_until(lambda: len(out.since(0)) > 5, 60):
                raise RuntimeError('no commands/safe before any fault: ' + optimiser.output()[-500:])
            for k in range(restarts):
                optimiser.kill()
                time.sleep(0.5)
                started = time.monotonic()
                optimiser = NodeProcess('optimiser', domain_id, params, log_dir=workdir)
                if wait_until(lambda s=started: len(out.since(s)) > 3, 60):
                    recover.append(time.monotonic() - started)
                else:
                    notes.append(f'restart {k}: no commands/safe within 60 s')
            stop.set()
            feeder.join()
            if not safety.alive():
                notes.append('safety_filter died')
        finally:
            observer.close()
            stopped = [safety.stop(), optimiser.stop()]
            codes = [code for code, _ in stopped]
            logs = ''.join(out for _, out in stopped)
    commands = out.all()
    if len(commands) and robot.violations(commands).any():
        notes.append('unsafe commands/safe')
    if codes != [0, 0] or 'Traceback' in logs:
        notes.append(f'exit codes {codes}' + (' with a traceback' if 'Traceback' in logs else ''))
    return CheckResult(
        name='optimiser_restart',
        what=f'optimiser SIGKILLed and started again {restarts} times while targets stream at 20 Hz',
        survived=len(recover) == restarts and not notes,
        lost='targets arriving while the optimiser was down (by design: only the newest matters)',
        rerun='face-retarget reliability --only optimiser_restart',
        details=[
            'graph: safety_filter + optimiser (20 Adam steps, 1 torch thread), each its own '
            'process; nothing else restarted, no parameter changed',
            f'commands/safe flowing again after each restart: {len(recover)}/{restarts}; time from '
            f'starting the new optimiser process: {", ".join(f"{t:.1f}" for t in recover)} s '
            '(mostly importing torch and loading the model)',
            f'{len(commands)} commands/safe messages, all safe',
            *notes,
        ],
    )


def watchdog_bound(robot, command: np.ndarray, timeout: float, rest_speed: float,
                   rate: float) -> float:
    """Documented worst case (`DriverSettings.time_to_rest`): timeout + distance to rest /
    rest_speed + three ticks."""
    settings = DriverSettings(control_rate=rate, watchdog_timeout=timeout, rest_speed=rest_speed)
    return settings.time_to_rest(float(np.abs(np.asarray(command) - robot.rest).max()))


@register('watchdog_rest')
def check_watchdog_rest(quick: bool, workdir: Path) -> CheckResult:
    trials = 1 if quick else 5
    robot = load_robot()
    defaults = DriverSettings()   # the driver declares its parameters from these
    rate, timeout, rest_speed = defaults.control_rate, defaults.watchdog_timeout, defaults.rest_speed
    # The farthest safe command from rest: every actuator at max, then the skin rule.
    far = robot.make_safe(robot.upper)
    bound = watchdog_bound(robot, far, timeout, rest_speed, rate)
    times: list[float] = []
    notes: list[str] = []
    with ros_domain() as domain_id:
        driver = NodeProcess('nikola_driver', domain_id, {}, log_dir=workdir)
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        try:
            from face_retarget.nodes.common import to_msg

            applied = _Applied(observer)
            direct = _publisher(observer, 'commands/direct')
            if not wait_until(lambda: len(applied.since(0)) > 3
                              and direct.get_subscription_count() > 0, 30):
                raise RuntimeError('driver not up: ' + driver.output()[-500:])
            time.sleep(0.3)
            for k in range(trials):
                # Hold the face far from rest for a while, then stop sending.
                for _ in range(10):
                    time.sleep(0.05)
                    direct.publish(to_msg(far, 'actuators'))
                last = time.monotonic()  # the moment of the last command
                if not wait_until(lambda s=last: any(np.array_equal(m, robot.rest)
                                                     for m in applied.since(s)), bound + 5):
                    notes.append(f'trial {k}: not at rest within {bound + 5:.1f} s')
                    continue
                at_rest = applied.first_arrival(last, lambda m: np.array_equal(m, robot.rest))
                times.append(at_rest - last)
        finally:
            observer.close()
            code, log = driver.stop()
    commands = applied.all()
    if len(commands) and robot.violations(commands).any():
        notes.append('unsafe command while easing to rest')
    if code != 0 or 'Traceback' in log:
        notes.append(f'driver exit {code}')
    late = [t for t in times if t > bound]
    return CheckResult(
        name='watchdog_rest',
        what=f'commands stopped {trials} times with the face at its farthest safe command from '
             'rest (driver defaults)',
        survived=len(times) == trials and not late and not notes,
        lost='nothing',
        rerun='face-retarget reliability --only watchdog_rest',
        details=[
            f'driver defaults: control_rate {rate:g} Hz, watchdog_timeout {timeout:g} s, '
            f'rest_speed {rest_speed:g} units/s; largest distance to rest '
            f'{np.abs(far - robot.rest).max():g} units',
            f'documented bound: watchdog_timeout + distance / rest_speed + 3 ticks = {bound:.3f} s',
            f'measured, last command to the face at rest: '
            f'{", ".join(f"{t:.2f}" for t in times)} s (max {max(times, default=0):.2f} s)',
            'every commands/applied message while easing to rest was safe',
            *notes,
        ],
    )
