"""Slow loris against a real `blendshape_ingest` (tcp_json, default limits): connections that
send half a frame (`{"t": 1, "blend`) or nothing and then say nothing, more of them than
`max_clients`; half a second later a phone connects and streams valid frames at 60 Hz.

What must hold: when the phone comes every slot is held by an attacker, yet the phone is
served within 1 s and every one of its frames is answered (eviction made room; no deadline
had run out yet); the attackers stay connected, and the node's deadlines free every slot they
still held.
"""

from __future__ import annotations

import json
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_retarget.live.ingest import encode_json_frame
from face_retarget.live.phone_servers import ServerLimits
from face_retarget.reliability import CheckResult, register
from face_retarget.reliability.ingest.fuzz import node_port
from face_retarget.reliability.ingest.inputs import valid_shapes
from face_retarget.testing.processes import NodeProcess, has_traceback, ros_domain
from face_retarget.testing.sockets import accept_queue, server_connections
from face_retarget.testing.waiting import Pacer, wait_until

HALF_FRAME = b'{"t": 1, "blend'
PHONE_DELAY = 0.5          # seconds between the attack and the phone connecting
SERVED_WITHIN = 1.0        # seconds: the phone's first answer must come this soon
DEFAULTS = ServerLimits()  # the node runs with these (only the port is chosen)


@dataclass
class Round:
    """One attack and what the phone got."""

    half_open: int
    silent: int
    held_when_phone_came: int = 0   # connections the node held when the phone connected
    first_answer_s: float = float('inf')
    sent: int = 0
    served: int = 0
    freed_after_s: float = float('inf')   # attack to the node holding none of its connections
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Served in time, every frame answered, every slot freed by the deadlines."""
        return (self.first_answer_s < SERVED_WITHIN and self.sent > 0 and self.served == self.sent
                and self.held_when_phone_came == min(self.half_open + self.silent,
                                                     DEFAULTS.max_clients)
                and self.freed_after_s < float('inf') and not self.problems)


def _attack(port: int, r: Round, rng: np.random.Generator, stream_s: float) -> None:
    attackers = []
    try:
        for k in range(r.half_open + r.silent):
            s = socket.create_connection(('127.0.0.1', port), timeout=10)
            if k < r.half_open:
                s.sendall(HALF_FRAME)
            attackers.append(s)
        attack_done = time.monotonic()
        if not wait_until(lambda: not accept_queue(port), 10):
            r.problems.append('the node did not accept every attacking connection in 10 s')
        # The scenario's half second between the attack and the phone (not a wait for anything).
        time.sleep(max(0.0, attack_done + PHONE_DELAY - time.monotonic()))
        r.held_when_phone_came = len(server_connections(port))
        _stream(port, r, rng, stream_s)
        # The attackers stay connected: only the node's deadlines can free their slots.
        if wait_until(lambda: not server_connections(port), 2 * DEFAULTS.first_frame_timeout + 5):
            r.freed_after_s = time.monotonic() - attack_done
    finally:
        for s in attackers:
            s.close()


def _stream(port: int, r: Round, rng: np.random.Generator, seconds: float) -> None:
    connected = time.monotonic()
    with socket.create_connection(('127.0.0.1', port), timeout=5) as phone, \
            phone.makefile('rb') as reader:
        pacer = Pacer(60.0)
        while time.monotonic() - connected < seconds:
            t = float(rng.uniform(0, 1e6))
            r.sent += 1
            try:
                phone.sendall(encode_json_frame(t, valid_shapes(rng)))
                line = reader.readline()
            except OSError as exc:
                r.problems.append(f'phone: {exc} after {r.served} frames served')
                return
            if not line or json.loads(line).get('ack') != t:
                r.problems.append(f'phone: frame {r.sent} answered {line[:200]!r}')
                return
            r.served += 1
            if r.served == 1:
                r.first_answer_s = time.monotonic() - connected
            pacer.wait()


def slow_loris(workdir: Path, rounds: list[tuple[int, int]], stream_s: float,
               seed: int = 0) -> tuple[list[Round], list[str]]:
    """Each (half_open, silent) attack against one node; the rounds and the node's problems."""
    rng = np.random.default_rng(seed)
    results, problems = [], []
    with ros_domain() as domain_id:
        ingest = NodeProcess('blendshape_ingest', domain_id, {'port': 0}, log_dir=workdir)
        try:
            port = node_port(ingest, 'tcp_json')
            for half_open, silent in rounds:
                results.append(Round(half_open, silent))
                _attack(port, results[-1], rng, stream_s)
            if not ingest.alive():
                problems.append('the node died')
        finally:
            code, log = ingest.stop()
    if code != 0:
        problems.append(f'exit status {code} on SIGINT')
    if has_traceback(log):
        problems.append('traceback in the node log: ' + log[log.index('Traceback'):][:300])
    return results, problems


def _describe(r: Round) -> str:
    first = f'{r.first_answer_s:.3f} s' if r.served else 'never'
    freed = f'{r.freed_after_s:.1f} s' if r.freed_after_s < float('inf') else 'NOT freed'
    text = (f'{r.half_open} half-frame + {r.silent} silent connections; the node held '
            f'{r.held_when_phone_came} when the phone came {PHONE_DELAY:g} s later; the phone: '
            f'first answer after {first} (must be < {SERVED_WITHIN:g} s), {r.served}/{r.sent} '
            f'frames at 60 Hz answered; the attackers, still connected, held no slot any more {freed} '
            'after the attack')
    return text + ''.join(f'; {p}' for p in r.problems)


@register('ingest_slow_loris')
def check_slow_loris(quick: bool, workdir: Path) -> CheckResult:
    """Half-open and silent connections cannot lock a phone out of a real blendshape_ingest."""
    rounds = [(50, 0)] if quick else [(50, 0), (0, 50), (200, 200)]
    results, problems = slow_loris(workdir, rounds, 2.0 if quick else 5.0)
    locked_out = sum(not r.ok for r in results)
    return CheckResult(
        name='ingest_slow_loris',
        what=f'{len(results)} slow-loris attacks ('
             + ', '.join(f'{r.half_open + r.silent} connections' for r in results)
             + ') on a real blendshape_ingest at its default limits, a phone streaming after each',
        survived=locked_out == 0 and not problems,
        lost=f'{locked_out} of {len(results)} phones locked out or served late',
        rerun='face-retarget reliability --only ingest_slow_loris',
        details=[
            f'node defaults: max_clients {DEFAULTS.max_clients}, first_frame_timeout '
            f'{DEFAULTS.first_frame_timeout:g} s, partial_line_timeout '
            f'{DEFAULTS.partial_line_timeout:g} s, client_timeout {DEFAULTS.client_timeout:g} s; '
            'a new client evicts the connection longest without a valid frame, never a '
            'streaming one',
            *[_describe(r) for r in results],
            *problems,
        ],
    )
