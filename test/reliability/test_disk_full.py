"""The disk fills during a collection, `face-retarget reliability --only disk_full` in short:
`collect` and the `collector` node in a process whose file size limit runs out part-way stop
with a clear error, leave the bag intact, and complete it exactly once resumed."""

from __future__ import annotations

import pytest

from face_retarget.reliability.disk_full import (
    DiskFull,
    cli_disk_full,
    collector_disk_full,
    segment_bytes,
)

pytestmark = pytest.mark.process


def _check(r: DiskFull) -> None:
    report = str(vars(r))
    assert not r.problems, report
    assert 0 < r.kept < r.samples, report               # it ran out part-way
    assert 'bag' in r.error and 'not written' in r.error and 'MiB free' in r.error, report
    assert f'{r.kept} of {r.samples} samples' in r.error, report
    assert r.bag_ok_after_failure and r.complete_exactly, report
    assert r.ok, report


def test_collect_out_of_space_keeps_its_last_checkpoint_and_resumes_exactly(tmp_path):
    r = cli_disk_full(tmp_path, samples=70)
    _check(r)
    assert 'face-retarget collect: error: ' in r.error and 'EFBIG' in r.error


@pytest.mark.graph
def test_the_collector_node_out_of_space_stays_up_and_a_restart_completes_the_bag(tmp_path):
    r = collector_disk_full(tmp_path, samples=70, limit=int(1.3 * segment_bytes(tmp_path, 1)))
    _check(r)
    assert r.alive_after_failure and 'node idle' in r.error

