"""A short soak, `face-retarget reliability --only soak --minutes N` in little: a human take at
60 Hz through the whole graph, memory and response time measured in a first and last window."""

from __future__ import annotations

import pytest

from face_retarget.reliability.graph.soak import soak

pytestmark = [pytest.mark.process, pytest.mark.graph]


def test_a_short_soak_answers_every_frame_in_time_with_no_node_error(tmp_path):
    r = soak(tmp_path, minutes=0.2)
    report = str(vars(r))
    assert not r.problems, report
    assert r.late == 0, report
    assert r.answered > 0.5 * r.sent > 0, report     # 12 s at 60 Hz, answered with commands
    assert set(r.rss_first_kib) == set(r.rss_last_kib) and len(r.rss_first_kib) == 7, report
    assert all(v > 0 for v in r.rss_last_kib.values()), report
    assert r.first_ms[1] < float('inf') and r.last_ms[1] < float('inf'), report
