"""Short version of `face-retarget reliability --only watchdog_rest`: the watchdog brings the
face to rest within its documented bound."""

from __future__ import annotations

import re

import pytest

from face_retarget.face.robot import load_robot
from face_retarget.live.smoothing import DriverSettings
from face_retarget.reliability.watchdog_rest import check_watchdog_rest, watchdog_bound

pytestmark = [pytest.mark.process, pytest.mark.graph]


def _report(result) -> str:
    return '\n'.join([result.what, result.lost, *result.details])


def test_watchdog_brings_the_face_to_rest_within_the_documented_bound(tmp_path):
    result = check_watchdog_rest(True, tmp_path)
    assert result.survived, _report(result)
    measured = float(re.search(r'\(max ([\d.]+) s\)', _report(result)).group(1))
    robot = load_robot()
    driver = DriverSettings()
    bound = watchdog_bound(robot, robot.make_safe(robot.upper), driver)
    # the defaults: 1 s of silence, then 255 units at 200 units/s (+ max(3 ticks, 0.1 s)): not
    # before, not after.
    assert bound == pytest.approx(1.0 + 255 / 200 + max(3 / driver.control_rate, 0.1))
    assert 1.0 + 255 / 200 - 0.1 <= measured <= bound
