"""Short version of `face-retarget reliability --only robot_link_restart`: the robot controller
process SIGKILLed and restarted twice under a stream of commands."""

from __future__ import annotations

import pytest

from face_retarget.reliability.robot_link_restart import check_robot_link_restart

pytestmark = [pytest.mark.process, pytest.mark.graph]


def _report(result) -> str:
    return '\n'.join([result.what, result.lost, *result.details])


def test_driver_reconnects_to_a_restarted_controller_and_sends_only_safe_frames(tmp_path):
    result = check_robot_link_restart(True, tmp_path)
    assert result.survived, _report(result)
    assert 'reconnected after every restart: 2/2' in _report(result)
    assert ' 0 unsafe' in _report(result) and '; 0 unexplained' in result.lost
