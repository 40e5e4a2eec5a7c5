"""A user's own timed face (`--face timed_face:make_face`, PYTHONPATH=test/support): only the
timed protocol (camera_rate, apply, read), no observe, as a lab's robot and camera would offer.

It runs the virtual face on its own clock. TIMED_FACE_FAULT injects a fault after
TIMED_FACE_FAULT_AFTER frames: `backwards` (the clock jumps back), `stall` (the next frame
comes 10 s later), `nan` (one frame of NaN), `hang` (read never returns).
TIMED_FACE_READ_DELAY (seconds per frame, wall time) slows it down, so that a test can kill a
collection half-way.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np

from face_retarget.face.sim import make_virtual_face


class TimedOnlyFace:
    name = 'timed_face (a user\'s face)'

    def __init__(self, robot, fault: str = '', after: int = 0, delay: float = 0.0) -> None:
        self._face = make_virtual_face(robot, seed=3)
        self.delay = delay
        self.camera_rate = self._face.camera_rate
        self.fault, self.after = fault, after
        self.frames = 0
        self._never = threading.Event()

    def apply(self, commands) -> None:
        self._face.apply(commands)

    def read(self):
        self.frames += 1
        if self.delay:
            time.sleep(self.delay)   # a slow camera, on the wall clock
        t, frame = self._face.read()
        if self.fault and self.frames > self.after:
            if self.fault == 'backwards':
                return t - 5.0, frame
            if self.fault == 'stall':
                return t + 10.0, frame
            if self.fault == 'nan' and self.frames == self.after + 1:
                return t, np.full_like(frame, np.nan)
            if self.fault == 'hang':
                self._never.wait()
        return t, frame


def make_face(robot):
    return TimedOnlyFace(robot, os.environ.get('TIMED_FACE_FAULT', ''),
                         int(os.environ.get('TIMED_FACE_FAULT_AFTER', '0')),
                         float(os.environ.get('TIMED_FACE_READ_DELAY', '0')))
