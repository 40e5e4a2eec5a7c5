"""Ingest under attack: malformed input against a real `blendshape_ingest` process.

Both protocols, each in its own node process. Generated (seeded) inputs, invalid by
construction (`inputs`): random bytes, truncated and oversized frames, wrong types,
NaN/inf, values out of range, missing and unknown names, deep nesting, integers too long to
convert, bad UTF-8; over TCP also lines of a megabyte without a newline, slow clients that never
finish a line, a phone closing mid-frame and more connections than `max_clients`
(`attacks`). After every batch a valid frame must still be served. An observer
subscribes to blendshapes/raw and checks every message it gets; the node's RSS is read from
/proc throughout; at the end the node must still be running and exit cleanly on SIGINT.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from face_retarget.reliability import CheckResult, register
from face_retarget.reliability.ingest.attacks import tcp_attacks, udp_attacks
from face_retarget.reliability.ingest.clients import (
    BATCH,
    CLIENT_TIMEOUT,
    FIRST_FRAME_TIMEOUT,
    MAX_CLIENTS,
    RAW,
    RSS_GROWTH_LIMIT_KIB,
    FuzzStats,
    Published,
    serve_valid,
)
from face_retarget.reliability.ingest.inputs import MAX_FRAME_BYTES
from face_retarget.testing.observer import GraphObserver
from face_retarget.testing.processes import NodeProcess, has_traceback, ros_domain


def node_port(node: NodeProcess, protocol: str) -> int:
    """The port a node started with port 0 says it listens on."""
    out = node.wait_for_output(f'listening for {protocol}', timeout=30)
    match = re.search(r'on [\d.]+:(\d+)', out)
    if match is None:
        raise RuntimeError(f'{node.name}: no port in its output:\n{out[-2000:]}')
    return int(match.group(1))


def fuzz_ingest(protocol: str, n: int, workdir: Path, seed: int = 0) -> FuzzStats:
    """`n` generated malformed inputs against a fresh node speaking `protocol`."""
    rng = np.random.default_rng(seed)
    stats = FuzzStats(protocol)
    params = {'protocol': protocol, 'port': 0, 'answer_wait': 0.0,
              'max_frame_bytes': MAX_FRAME_BYTES, 'max_clients': MAX_CLIENTS,
              'client_timeout': CLIENT_TIMEOUT, 'first_frame_timeout': FIRST_FRAME_TIMEOUT}
    with ros_domain() as domain_id:
        ingest = NodeProcess('blendshape_ingest', domain_id, params, log_dir=workdir)
        observer = None
        try:
            port = node_port(ingest, protocol)
            observer = GraphObserver(domain_id, 'reliability_observer', background=True)
            recorder = observer.recorder(sensor=[RAW])
            published = Published(recorder)
            if not recorder.wait_for_publishers(30):
                raise RuntimeError('blendshapes/raw never matched the observer')
            stats.rss_start_kib = stats.rss_peak_kib = ingest.rss_kib()
            if protocol == 'tcp_json':
                serve_valid(port, published, rng, stats)  # warm-up: the first frame works
                tcp_attacks(port, n, published, rng, stats, ingest)
            else:
                udp_attacks(port, n, published, rng, stats, ingest)
            # Both end with a valid frame published: everything before it has arrived.
            stats.rss_end_kib = ingest.rss_kib()
            stats.rss_peak_kib = max(stats.rss_peak_kib, stats.rss_end_kib)
            stats.alive = ingest.alive()
            stats.published = len(published.messages())
            stats.published_invalid = published.invalid()
        finally:
            if observer is not None:
                observer.close()
            stats.exit_code, log = ingest.stop()
    stats.traceback = has_traceback(log)
    if stats.traceback:
        stats.notes.append('traceback in the node log: ' + log[log.index('Traceback'):][:300])
    return stats


def _describe(s: FuzzStats) -> list[str]:
    kinds = ', '.join(f'{k} {v}' for k, v in sorted(s.inputs.items()))
    lines = [
        f'{s.protocol}: {s.total} malformed inputs ({kinds})',
        f'{s.protocol}: node alive after all of them: {"yes" if s.alive else "NO"}; exit on SIGINT '
        f'{s.exit_code}; traceback in log: {"YES" if s.traceback else "no"}',
        f'{s.protocol}: RSS {s.rss_start_kib / 1024:.1f} MiB at start, peak '
        f'{s.rss_peak_kib / 1024:.1f} MiB, {s.rss_end_kib / 1024:.1f} MiB at the end '
        f'(limit: +{RSS_GROWTH_LIMIT_KIB // 1024} MiB)',
        f'{s.protocol}: blendshapes/raw messages {s.published}, invalid or not sent validly: '
        f'{s.published_invalid}; valid frames after a batch served {s.valid_served}/{s.valid_sent}',
    ]
    if s.protocol == 'tcp_json':
        lines.append(f'tcp_json: every malformed line answered with an error: '
                     f'{s.answered_with_error}; unanswered {len(s.unanswered)}')
        if s.flood:
            lines.append(f'tcp_json: max_clients {MAX_CLIENTS}: {s.flood}; '
                         f'{MAX_CLIENTS} slow clients dropped after {s.slow_dropped_after:.1f} s '
                         f'(client_timeout {CLIENT_TIMEOUT:g} s)')
    lines += [f'{s.protocol}: {note}' for note in (s.unanswered[:5] + s.notes)]
    return lines


@register('ingest_fuzz')
def check_ingest_fuzz(quick: bool, workdir: Path) -> CheckResult:
    """Malformed input against real blendshape_ingest processes, both protocols."""
    n = 300 if quick else 10_000
    results = [fuzz_ingest(protocol, n, workdir, seed=k)
               for k, protocol in enumerate(('tcp_json', 'livelink_udp'))]
    invalid = sum(s.published_invalid for s in results)
    missed = sum(s.valid_sent - s.valid_served for s in results)
    return CheckResult(
        name='ingest_fuzz',
        what=' + '.join(f'{s.total} malformed {s.protocol} inputs' for s in results)
        + ' against a real blendshape_ingest process each',
        survived=all(s.ok for s in results),
        lost=f'{invalid} invalid messages published, {missed} valid frames not served',
        rerun='face-retarget reliability --only ingest_fuzz',
        details=[
            f'node parameters: max_frame_bytes {MAX_FRAME_BYTES}, max_clients {MAX_CLIENTS}, '
            f'client_timeout {CLIENT_TIMEOUT:g} s, first_frame_timeout {FIRST_FRAME_TIMEOUT:g} s '
            f'(a connection sends {BATCH} malformed lines before its first valid frame), '
            f'answer_wait 0; a valid frame after every {BATCH} malformed inputs',
            *[line for s in results for line in _describe(s)],
        ],
    )
