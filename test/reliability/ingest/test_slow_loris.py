"""Slow loris, `face-retarget reliability --only ingest_slow_loris` in short: fifty
connections each send half a frame and say nothing; a phone connecting half a second later
to a real blendshape_ingest at its default limits is served within 1 s."""

from __future__ import annotations

import pytest

from face_retarget.reliability.ingest.slow_loris import slow_loris

pytestmark = [pytest.mark.process, pytest.mark.graph]


def test_fifty_half_frames_do_not_lock_out_a_phone(tmp_path):
    (r,), problems = slow_loris(tmp_path, [(50, 0)], stream_s=1.0)
    report = str(vars(r))
    assert not problems, problems
    assert r.held_when_phone_came == 8, report    # every slot held by an attacker
    assert r.served == r.sent > 30, report         # a second at 60 Hz, every frame answered
    assert r.first_answer_s < 1.0, report
    assert r.freed_after_s < float('inf') and r.ok, report  # the deadlines freed the rest
