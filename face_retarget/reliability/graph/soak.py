"""A long run stays flat: a human take streamed at 60 Hz through the whole graph for N minutes.

The phone (`running.Phone`) streams the committed alex_rom_3 take, looped, without waiting for
answers; each frame is timed to its answer. Every node's RSS is sampled throughout. The first
and the last window (5 minutes each, a third of the run when it is shorter than 15 minutes) are
compared: RSS of every node and the p50/p99 response time must be equal within noise; no frame
may be answered late (at ingest's answer_wait: no fresh commands came, a backlog); no node may
log an error.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_retarget.reliability import CheckResult, register
from face_retarget.reliability.graph.fuzz import take_frames
from face_retarget.reliability.graph.running import ANSWER_WAIT, node_problems, running_graph
from face_retarget.testing.processes import ros_domain

WINDOW_S = 300.0           # the "first and last 5 minutes"
RSS_NOISE_KIB = 8 * 1024   # growth allowed per node, or RSS_NOISE_FRACTION of it, the larger
RSS_NOISE_FRACTION = 0.05
# Response time: the last window may be up to NOISE_FACTOR times the first, plus these. A
# 2-core machine shared with other work moves p50 by half between two minutes (measured: 47 ->
# 73 ms in a 3-minute soak); a backlog grows without bound, far past this.
NOISE_FACTOR = 2.0
P50_NOISE_S, P99_NOISE_S = 0.010, 0.050
QUICK_MINUTES = 0.4
FULL_MINUTES = 30.0
minutes_setting: float | None = None   # `face-retarget reliability --minutes N`


def set_minutes(minutes: float | None) -> None:
    """The soak's length for the next run (None: the default of quick or full)."""
    global minutes_setting
    minutes_setting = minutes


@dataclass
class SoakResult:
    """RSS per node and response times, first vs last window."""

    minutes: float
    window_s: float
    rss_first_kib: dict[str, float] = field(default_factory=dict)
    rss_last_kib: dict[str, float] = field(default_factory=dict)
    first_ms: tuple[float, float] = (0.0, 0.0)   # p50, p99
    last_ms: tuple[float, float] = (0.0, 0.0)
    answered: int = 0
    sent: int = 0
    late: int = 0
    problems: list[str] = field(default_factory=list)

    def rss_grown(self) -> list[str]:
        """Nodes whose RSS grew beyond noise from the first window to the last."""
        return [name for name, first in self.rss_first_kib.items()
                if self.rss_last_kib[name] - first > max(RSS_NOISE_KIB, RSS_NOISE_FRACTION * first)]

    def slower(self) -> bool:
        """Whether the last window's p50 or p99 is beyond noise of the first's."""
        (f50, f99), (l50, l99) = self.first_ms, self.last_ms
        return (l50 > NOISE_FACTOR * f50 + 1000 * P50_NOISE_S
                or l99 > NOISE_FACTOR * f99 + 1000 * P99_NOISE_S)

    @property
    def ok(self) -> bool:
        """Flat memory and response time, nothing late, no node problems."""
        return (not self.rss_grown() and not self.slower() and self.late == 0
                and self.answered > 0 and not self.problems)


def _percentiles_ms(latencies: list[float]) -> tuple[float, float]:
    if not latencies:
        return float('inf'), float('inf')
    values = 1000 * np.asarray(latencies)
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def soak(workdir: Path, minutes: float) -> SoakResult:
    """Stream the take through a running graph for `minutes`, measuring as described above."""
    duration = 60.0 * minutes
    window = min(WINDOW_S, duration / 3)
    result = SoakResult(minutes, window)
    samples: list[tuple[float, dict[str, int]]] = []
    with ros_domain() as domain_id, running_graph(domain_id, workdir, take_frames()) as graph:
        phone = graph.phone
        start = time.monotonic()
        sent_before = phone.log.sent
        step = max(0.5, min(10.0, window / 10))
        while time.monotonic() - start < duration:
            samples.append((time.monotonic() - start,
                            {name: node.rss_kib() for name, node in graph.nodes.items()}))
            # RSS sampling pace, not a wait for anything: the phone streams meanwhile.
            time.sleep(min(step, max(0.0, duration - (time.monotonic() - start))))
        samples.append((time.monotonic() - start,
                        {name: node.rss_kib() for name, node in graph.nodes.items()}))
        responses = [(at - start, s) for at, s in list(phone.log.responses) if at >= start]
        result.sent = phone.log.sent - sent_before
        result.problems = node_problems(graph) + phone.log.problems
    result.answered = len(responses)
    result.late = sum(s >= 0.95 * ANSWER_WAIT for _, s in responses)
    first = [s for at, s in responses if at < window]
    last = [s for at, s in responses if at >= duration - window]
    result.first_ms, result.last_ms = _percentiles_ms(first), _percentiles_ms(last)
    for name in graph.nodes:
        result.rss_first_kib[name] = float(np.mean([r[name] for at, r in samples if at < window]))
        result.rss_last_kib[name] = float(np.mean(
            [r[name] for at, r in samples if at >= duration - window]))
    return result


@register('soak')
def check_soak(quick: bool, workdir: Path) -> CheckResult:
    """A human take at 60 Hz through the whole graph for N minutes: flat memory and latency."""
    minutes = minutes_setting or (QUICK_MINUTES if quick else FULL_MINUTES)
    r = soak(workdir, minutes)
    grown = r.rss_grown()
    window = f'{r.window_s / 60:g} min' if r.window_s >= 60 else f'{r.window_s:.0f} s'
    return CheckResult(
        name='soak',
        what=f'{minutes:g} minutes of a human take at 60 Hz through the whole graph '
             f'({r.sent} frames)',
        survived=r.ok,
        lost=f'{r.late} frames answered late, {len(grown)} nodes whose memory grew'
             + (', slower at the end' if r.slower() else ''),
        rerun=f'face-retarget reliability --only soak --minutes {minutes:g}',
        details=[
            f'first vs last {window}: response time p50 {r.first_ms[0]:.1f} -> '
            f'{r.last_ms[0]:.1f} ms, p99 {r.first_ms[1]:.1f} -> {r.last_ms[1]:.1f} ms '
            f'(noise allowed: x{NOISE_FACTOR:g} and +{1000 * P50_NOISE_S:g} / '
            f'+{1000 * P99_NOISE_S:g} ms)',
            'RSS per node, first -> last window (MiB): ' + ', '.join(
                f'{name} {r.rss_first_kib[name] / 1024:.1f} -> {r.rss_last_kib[name] / 1024:.1f}'
                for name in r.rss_first_kib)
            + f' (noise allowed: +{RSS_NOISE_KIB // 1024} MiB or +{100 * RSS_NOISE_FRACTION:g} %)',
            f'{r.answered} of {r.sent} frames answered with commands; late (at answer_wait '
            f'{ANSWER_WAIT:g} s, no fresh commands: a backlog): {r.late}',
            *(r.problems or ['no node died or logged an error']),
        ],
    )
