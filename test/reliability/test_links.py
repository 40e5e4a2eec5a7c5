"""Broken links, the short versions of the reliability checks: the robot controller process
SIGKILLed and restarted, the optimiser SIGKILLed and restarted, and the watchdog bringing the
face to rest within its documented bound."""

from __future__ import annotations

import re

import pytest

from face_retarget.face.robot import load_robot
from face_retarget.reliability.links import (
    check_optimiser_restart,
    check_robot_link_restart,
    check_watchdog_rest,
    watchdog_bound,
)


def _report(result) -> str:
    return '\n'.join([result.what, result.lost, *result.details])


def test_driver_reconnects_to_a_restarted_controller_and_sends_only_safe_frames(tmp_path):
    result = check_robot_link_restart(True, tmp_path)
    assert result.survived, _report(result)
    assert 'reconnected after every restart: 2/2' in _report(result)
    assert ' 0 unsafe' in _report(result) and '0 outside an outage' in result.lost


def test_graph_recovers_from_an_optimiser_restart(tmp_path):
    result = check_optimiser_restart(True, tmp_path)
    assert result.survived, _report(result)
    assert 'flowing again after each restart: 1/1' in _report(result)


def test_watchdog_brings_the_face_to_rest_within_the_documented_bound(tmp_path):
    result = check_watchdog_rest(True, tmp_path)
    assert result.survived, _report(result)
    measured = float(re.search(r'\(max ([\d.]+) s\)', _report(result)).group(1))
    robot = load_robot()
    bound = watchdog_bound(robot, robot.make_safe(robot.upper), 1.0, 200.0, 20.0)
    # 1 s of silence, then 255 units at 200 units/s (+3 ticks): not before, not after.
    assert bound == pytest.approx(1.0 + 255 / 200 + 3 / 20)
    assert 1.0 + 255 / 200 - 0.1 <= measured <= bound
