"""Ingest under attack, short version of `face-retarget reliability --only ingest_fuzz`: a few
hundred malformed inputs per protocol against a real blendshape_ingest process."""

from __future__ import annotations

import pytest

from face_retarget.reliability.ingest.fuzz import fuzz_ingest

pytestmark = [pytest.mark.process, pytest.mark.graph]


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
    # 12 simultaneous beside a streaming phone, max_clients 4: the phone keeps its slot, the
    # newest 3 are served and 9 evicted (_check: no notes, so the phone was served throughout);
    # slow clients dropped after ~1 s.
    assert stats.flood_refused == 9
    assert 0.9 <= stats.slow_dropped_after < 5.0


def test_livelink_udp_ingest_survives_malformed_datagrams(tmp_path):
    stats = fuzz_ingest('livelink_udp', 300, tmp_path, seed=12)
    _check(stats)
    assert stats.total == 300 and len(stats.inputs) >= 8
