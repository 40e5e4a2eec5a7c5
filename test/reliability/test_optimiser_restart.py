"""Short version of `face-retarget reliability --only optimiser_restart`: the optimiser
SIGKILLed and restarted while targets stream."""

from __future__ import annotations

import pytest

from face_retarget.reliability.optimiser_restart import check_optimiser_restart

pytestmark = [pytest.mark.process, pytest.mark.graph]


def _report(result) -> str:
    return '\n'.join([result.what, result.lost, *result.details])


def test_graph_recovers_from_an_optimiser_restart(tmp_path):
    result = check_optimiser_restart(True, tmp_path)
    assert result.survived, _report(result)
    assert 'flowing again after each restart: 1/1' in _report(result)
