"""The live path simulated without ROS: what a moving face shows, frame by frame, for a driver
setting, in seconds instead of a run of the whole graph.

The same pieces the nodes run, on one simulated clock:

    phone frame sent at t_k ──(software latency: ingest, calibration, solve, safety filter)──>
    driver: `live.safety.SafeSetpoints.push` ── ticks at the control rate ──> `tick` ──(hop)──>
    face: `VirtualFace.apply_at` (delays, lags, rate limits, skin play) ── camera at its own
    rate ──> `capture`

The commands are solved beforehand, one per phone frame (the optimiser node's methods have no
state from frame to frame except adam's warm start). The latency has an exponential jitter, the
driver's timer fires late by an exponential amount, and the ticks and camera frames start at
random phases (`seed`), as two unsynchronised clocks do. What it leaves out: frames the
optimiser skips when it is busy, and DDS losses; `face-retarget bench` measures the graph
itself beside this and shows both, so the simulation is checked on every bench run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from face_retarget.face.sim import VirtualFace
from face_retarget.live.safety import SafeSetpoints
from face_retarget.live.smoothing import DriverSettings

START = 0.5   # s of simulated time before the first phone frame: the driver and camera run


@dataclass(frozen=True)
class PathTiming:
    """The software's timing between the phone and the face, as simulated (seconds)."""

    latency: float = 0.009          # phone send -> the command at the driver
    latency_jitter: float = 0.003   # mean of an exponential extra on each command
    tick_jitter: float = 0.002      # mean of an exponential lateness of each driver tick
    hop: float = 0.001              # driver tick -> the face starts moving

    def __post_init__(self) -> None:
        if min(self.latency, self.latency_jitter, self.tick_jitter, self.hop) < 0:
            raise ValueError(f'every time of {self} must be >= 0')

    @classmethod
    def from_latency(cls, median: float, p99: float) -> PathTiming:
        """The latency of a measured median and 99th percentile (seconds), as a constant plus
        an exponential (whose median is ln 2 and 99th percentile ln 100 times its mean)."""
        if not 0 <= median <= p99:
            raise ValueError(f'need 0 <= median <= p99, got {median} and {p99}')
        jitter = (p99 - median) / (np.log(100.0) - np.log(2.0))
        return cls(latency=max(0.0, median - jitter * np.log(2.0)), latency_jitter=float(jitter))


def simulate_live_path(
    send_times: ArrayLike, commands: ArrayLike, face: VirtualFace,
    settings: DriverSettings | None = None, timing: PathTiming | None = None, seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The camera frames of `face` while `commands` (N, C), one per phone frame sent at
    `send_times` (N,), go through the driver: (capture times (M,), raw readings (M, 52)).

    `face` must be fresh (it keeps its state; its clock is taken as START s before the first
    send); its camera runs at `face.camera_rate` from then until 0.3 s after the last send. A
    frame arrives `face.dynamics.camera_latency` after its capture time.
    """
    settings, timing = settings or DriverSettings(), timing or PathTiming()
    sent = np.asarray(send_times, dtype=np.float64)
    cmds = np.atleast_2d(np.asarray(commands, dtype=np.float64))
    if sent.ndim != 1 or sent.size == 0 or cmds.shape[0] != sent.size:
        raise ValueError(f'{sent.size} send times for {cmds.shape[0]} commands')
    if np.any(np.diff(sent) < 0):
        raise ValueError('send times must not go backwards')
    rng = np.random.default_rng(seed)
    jitter = (rng.exponential(timing.latency_jitter, sent.size) if timing.latency_jitter
              else np.zeros(sent.size))
    arrive = np.maximum.accumulate(sent + timing.latency + jitter)   # in order, as DDS keeps it
    begin, end = sent[0] - START, sent[-1] + 0.3
    period = 1.0 / settings.control_rate
    ticks = np.arange(begin + rng.uniform(0, period), end, period)
    if timing.tick_jitter:
        ticks = np.sort(ticks + rng.exponential(timing.tick_jitter, ticks.size))
    frame = 1.0 / face.camera_rate
    captures = np.arange(begin + rng.uniform(0, frame), end, frame)
    # one timeline; at equal times a command arrives before a tick, a tick before a capture
    times = np.concatenate([arrive, ticks, captures])
    kinds = np.concatenate([np.zeros(arrive.size, np.int64), np.ones(ticks.size, np.int64),
                            np.full(captures.size, 2, np.int64)])
    which = np.concatenate([np.arange(arrive.size), np.arange(ticks.size),
                            np.arange(captures.size)])
    driver = SafeSetpoints(face.robot, settings)
    frames = np.zeros((captures.size, 52))
    offset = face.clock - begin     # the face's own clock starts at its clock now
    for k in np.lexsort((kinds, times)):
        t = float(times[k])
        if kinds[k] == 0:
            driver.push(cmds[which[k]], t)
        elif kinds[k] == 1:
            face.apply_at(t + offset + timing.hop, driver.tick(t))
        else:
            frames[which[k]] = face.capture(t + offset)
    return captures, frames
