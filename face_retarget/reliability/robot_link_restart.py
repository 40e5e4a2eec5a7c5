"""A broken robot link: the controller (a TCP server process) SIGKILLed and restarted under a
stream of commands. The driver must reconnect by itself, keep ticking meanwhile and send only
safe frames with strictly increasing seq.

A phone disconnecting mid-frame is part of `ingest_fuzz` (half a line, close, next connection
served).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from face_retarget.face.robot import load_robot
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.observer import GraphObserver, wait_for_subscribers
from face_retarget.testing.processes import NodeProcess, exit_problems, ros_domain
from face_retarget.testing.waiting import Pacer, wait_until

APPLIED = 'commands/applied'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port: int = s.getsockname()[1]
        return port


class _Controller:
    """The fake controller process (`fake_controller`), started and SIGKILLed on one port."""

    def __init__(self, port: int, log: Path) -> None:
        self.port, self.log = port, log
        self.proc: subprocess.Popen[bytes] | None = None

    def lines(self) -> list[dict[str, Any]]:
        if not self.log.exists():
            return []
        out = []
        for line in self.log.read_text().splitlines():
            with contextlib.suppress(ValueError):  # the last line may be half-written
                out.append(json.loads(line))
        return out

    def hellos(self) -> int:
        return sum('hello' in x for x in self.lines())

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
    """SIGKILL and restart the robot controller under a stream of commands."""
    restarts = 2 if quick else 8
    robot = load_robot()
    rng = np.random.default_rng(2)
    controller = _Controller(_free_port(), workdir / 'controller.jsonl')
    reconnects: list[float] = []
    outages: list[tuple[float, float]] = []   # wall clock: kill .. driver's hello again
    down_times: list[tuple[float, float]] = []   # wall clock: kill .. controller listening again
    notes: list[str] = []
    with ros_domain() as domain_id:
        controller.start()
        driver = NodeProcess('nikola_driver', domain_id,
                      {'backend': 'tcp', 'port': controller.port, 'control_rate': 50.0,
                       'reconnect_max': 0.5, 'watchdog_timeout': 30.0}, log_dir=workdir)
        observer = GraphObserver(domain_id, 'reliability_observer', background=True)
        try:
            from std_msgs.msg import Float32MultiArray

            from face_retarget.nodes.common import COMMAND_QOS, to_msg

            applied = observer.recorder(command=[APPLIED])
            safe = observer.node.create_publisher(Float32MultiArray, 'commands/safe', COMMAND_QOS)
            stop = threading.Event()

            def feed() -> None:  # a changing stream of commands at 10 Hz, as the optimiser sends
                pacer = Pacer(10.0)
                while not stop.is_set():
                    target = robot.make_safe(robot.sample_commands(rng, 1)[0])
                    safe.publish(to_msg(target, 'actuators'))
                    pacer.wait()

            if not wait_until(lambda: controller.hellos() > 0, 30):
                raise RuntimeError('driver never connected: ' + driver.output()[-500:])
            # The faults start once this process hears the driver and the driver hears it:
            # without the wait a slow discovery hid the first outage's traffic from the check.
            if not (applied.wait_for_publishers(30) and wait_for_subscribers(safe, 30)
                    and applied.wait_for(APPLIED, 1, timeout=30)):
                raise RuntimeError('the check and the driver did not discover each other in 30 s')
            feeder = threading.Thread(target=feed, daemon=True)
            feeder.start()
            for k in range(restarts):
                # The fault schedule (random, seeded): how long the controller stays up, then
                # down. Durations of the fault, not waits for anything.
                time.sleep(float(rng.uniform(0.3, 1.0)))   # connected and streaming
                controller.kill()
                down_wall = time.time()
                time.sleep(float(rng.uniform(0.3, 1.5)))   # controller down
                hellos = controller.hellos()
                listening = controller.start()
                down_times.append((down_wall, time.time()))
                def greeted(before: int = hellos) -> bool:
                    return controller.hellos() > before

                if wait_until(greeted, 20):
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
            # Counted by when the driver published (source timestamps), not by when this
            # process took them: a loaded observer takes late, the driver must not publish late.
            flowing_during_outage = [len(applied.sent_between(APPLIED, start, end))
                                     for start, end in down_times]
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
    notes += exit_problems('nikola_driver', code, log)
    if min(flowing_during_outage, default=1) == 0:
        notes.append('commands/applied stopped while the controller was down')
    gaps = int(sum(b - a - 1 for a, b in itertools.pairwise(seqs)))
    # Every tick missing at the controller must fall in an outage (kill .. reconnected), or
    # be one the link itself counted as replaced by a newer one while connected (its writer
    # fell behind on a loaded machine: newest wins); any other gap is a loss.
    outside = sum(
        b['seq'] - a['seq'] - 1 for a, b in itertools.pairwise(frames)
        if b['seq'] - a['seq'] > 1 and not any(a['t'] <= end and b['t'] >= start
                                               for start, end in outages))
    closed = re.search(r'robot link closed: .*\((\d+) of them while connected\)', log)
    replaced = int(closed.group(1)) if closed else 0
    if closed is None:
        notes.append("the driver's log has no robot link summary")
    unexplained = max(0, outside - replaced)
    if unexplained:
        notes.append(f'{unexplained} ticks missing outside any outage, beyond the {replaced} the '
                     'link replaced while connected')
    return CheckResult(
        name='robot_link_restart',
        what=f'robot controller (a TCP server process) SIGKILLed and restarted {restarts} times '
             'under a stream of commands',
        survived=len(reconnects) == restarts and not notes,
        lost=f'{gaps} ticks not delivered, while the controller was down or reconnecting or '
             f'replaced by a newer tick before the link could write them (newest-wins by '
             f'design: {outside} outside an outage, {replaced} counted as replaced while '
             f'connected); {unexplained} unexplained',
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
