"""Strangers on the DDS graph, `face-retarget reliability --only dds_fuzz` in short: hostile
messages on every subscribed topic of the running graph while a phone streams through it."""

from __future__ import annotations

import pytest

from face_retarget.reliability.graph.fuzz import FUZZED, dds_fuzz

pytestmark = [pytest.mark.process, pytest.mark.graph]


def test_hostile_messages_on_every_topic_leave_every_node_alive_and_nothing_unsafe_out(tmp_path):
    results, unsafe, problems, phone = dds_fuzz(tmp_path, 120, seed=5)
    assert not problems, problems                       # alive, no error in any log
    assert [r.topic for r in results] == list(FUZZED)
    assert all(r.sent == 120 for r in results)
    assert unsafe == dict.fromkeys(unsafe, 0), unsafe    # nothing unsafe published
    assert phone['unsafe'] == 0 and phone['with_commands'] > 0, phone
    for r in results:                                   # valid data still gets through
        assert r.probes_through == r.probes, r
    commands = results[list(FUZZED).index('commands/safe')].kinds
    assert {'every_pair_both_full', 'nan', 'empty', 'huge'} <= set(commands), commands
