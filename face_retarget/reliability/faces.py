"""Faces for fault injection: the virtual face, slowed down like a robot that needs to settle.

Used as ``--face face_retarget.reliability.faces:slow_sim``; the delay per read comes from
FACE_RETARGET_SLOW_FACE_DELAY (seconds), so a check can kill a collection half-way.
"""

from __future__ import annotations

import os
import time

import numpy as np

from face_retarget.face.robot import RobotDescription
from face_retarget.face.sim import make_virtual_face


class SlowFace:
    """The virtual face, `delay` seconds per read: a robot that takes time to settle."""

    def __init__(self, robot: RobotDescription, delay: float) -> None:
        self.inner = make_virtual_face(robot, seed=0)
        self.delay = delay

    def observe(self, commands: np.ndarray) -> np.ndarray:
        """The virtual face's settled readings, after the delay."""
        time.sleep(self.delay * len(commands))
        return self.inner.observe(commands)


def slow_sim(robot: RobotDescription) -> SlowFace:
    """The `--face` factory: the delay comes from FACE_RETARGET_SLOW_FACE_DELAY."""
    return SlowFace(robot, float(os.environ.get('FACE_RETARGET_SLOW_FACE_DELAY', '0.002')))
