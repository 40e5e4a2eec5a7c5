"""The message checks every node applies to what arrives on a topic (anyone on the domain can
publish): sizes, NaN/inf, blendshapes far outside [0, 1], and unsafe commands where a node
takes only safe ones."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Float32MultiArray

from face_retarget.face.robot import load_robot
from face_retarget.nodes.common import blendshapes_from_msg, from_msg, safe_commands


def _msg(values) -> Float32MultiArray:
    msg = Float32MultiArray()
    msg.data = [float(v) for v in values]
    return msg


def test_blendshapes_within_ingests_tolerance_pass_and_garbage_is_refused_by_name():
    ok = np.full(52, 0.5)
    ok[0], ok[1] = 1.05, -0.05        # ARKit's small overshoots
    np.testing.assert_allclose(blendshapes_from_msg(_msg(ok), 'blendshapes/raw'), ok, atol=1e-6)
    far = np.full(52, 0.5)
    far[24] = 1e30
    with pytest.raises(ValueError, match=r'blendshapes/raw: \w+ is 1e\+30, outside \[0, 1\]'):
        blendshapes_from_msg(_msg(far), 'blendshapes/raw')
    for bad, message in ((np.full(52, -2.0), 'outside'), (np.full(51, 0.5), 'expected 52'),
                         (np.full(52, np.nan), 'NaN or inf'), ([], 'got 0')):
        with pytest.raises(ValueError, match=message):
            blendshapes_from_msg(_msg(bad), 'blendshapes/target')
    assert from_msg(_msg(np.full(32, 1e6)), 32, 'commands/solved').max() == 1e6  # commands: the
    # safety filter's job, not this check's


class _Warnings:
    """What a node's ThrottledWarnings would log: (reason, text) pairs."""

    def __init__(self) -> None:
        self.said: list[tuple[str, str]] = []

    def warn(self, reason: str, text: str) -> None:
        self.said.append((reason, text))


def test_safe_commands_pass_and_unsafe_or_broken_ones_are_refused_saying_why():
    robot = load_robot()
    i, j = robot.antagonistic_pairs[0]
    tearing = robot.rest.copy()
    tearing[i], tearing[j] = robot.upper[i], robot.upper[j]
    beyond = robot.rest.copy()
    beyond[0] = robot.upper[0] + 10
    warnings = _Warnings()
    ok = safe_commands(_msg(robot.rest), robot, 'commands/applied', warnings, 'kept the last')
    np.testing.assert_array_equal(ok, robot.rest)
    assert warnings.said == []
    for bad, reason, why in ((tearing, 'unsafe_commands', 'antagonistic pair'),
                             (beyond, 'unsafe_commands', 'breaks a range'),
                             (robot.rest[:-1], 'bad_commands', f'expected {robot.num_actuators}'),
                             (np.full(robot.num_actuators, np.nan), 'bad_commands', 'NaN')):
        assert safe_commands(_msg(bad), robot, 'commands/applied', warnings, 'kept the last') is None
        said_reason, text = warnings.said[-1]
        assert said_reason == reason and text.startswith('kept the last: ') and why in text
    assert len(warnings.said) == 4
