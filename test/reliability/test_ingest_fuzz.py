"""Ingest under attack, short version of `face-retarget reliability --only ingest_fuzz`: a few
hundred malformed inputs per protocol against a real blendshape_ingest process; and the
listening socket is on loopback unless `host` says otherwise."""

from __future__ import annotations

import re
from pathlib import Path

from support import node_processes

from face_retarget.reliability.ingest_fuzz import fuzz_ingest


def _check(stats):
    report = '\n'.join([f'{k}: {v}' for k, v in vars(stats).items()])
    assert stats.alive and stats.exit_code == 0 and not stats.traceback, report
    assert stats.published_invalid == 0, report
    assert stats.valid_sent >= 1 and stats.valid_served == stats.valid_sent, report
    assert stats.rss_peak_kib - stats.rss_start_kib < 40 * 1024, report
    assert not stats.notes and not stats.unanswered, report


def test_tcp_json_ingest_survives_malformed_input_slow_clients_and_floods(tmp_path):
    stats = fuzz_ingest('tcp_json', 300, tmp_path, seed=11)
    _check(stats)
    assert stats.total >= 300
    # Every malformed line got its own error answer (the megabyte line included).
    assert stats.answered_with_error == 300 + stats.inputs['megabyte_line']
    assert {'deep_nesting', 'huge_integer', 'non_finite', 'oversized'} <= set(stats.inputs)
    # max_clients 4 of 12 simultaneous: exactly 8 refused (_check: no notes, so 4 served);
    # slow clients dropped after ~1 s.
    assert stats.flood_refused == 8
    assert 0.9 <= stats.slow_dropped_after < 5.0


def test_livelink_udp_ingest_survives_malformed_datagrams(tmp_path):
    stats = fuzz_ingest('livelink_udp', 300, tmp_path, seed=12)
    _check(stats)
    assert stats.total == 300 and len(stats.inputs) >= 8


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp) of sockets listening on `port`."""
    found = []
    for line in Path('/proc/net/tcp').read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        if state == '0A' and int(local.split(':')[1], 16) == port:
            found.append(local.split(':')[0])
    return found


def test_ingest_listens_on_loopback_by_default(ros_domain, tmp_path):
    with node_processes(ros_domain, [('blendshape_ingest', {'port': 0})], tmp_path) as procs:
        ingest = procs['blendshape_ingest']
        ingest.wait_for_output('listening for tcp_json')
        match = re.search(r'on ([\d.]+):(\d+)', ingest.output())
        assert match.group(1) == '127.0.0.1'
        assert _listening(int(match.group(2))) == ['0100007F']  # 127.0.0.1, nothing else
