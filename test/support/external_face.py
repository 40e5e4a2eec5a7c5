"""A user's own face backend, importable as `--face external_face:make_face` (PYTHONPATH=test).

It wraps the virtual face and can be slowed down (EXTERNAL_FACE_DELAY seconds per read) so a
test can kill a collection half-way.
"""

import os
import time

from face_retarget.face.sim import make_virtual_face


class SlowFace:
    def __init__(self, robot, delay):
        self.inner = make_virtual_face(robot, seed=3)
        self.delay = delay

    def observe(self, commands):
        time.sleep(self.delay * len(commands))
        return self.inner.observe(commands)


def make_face(robot):
    return SlowFace(robot, float(os.environ.get('EXTERNAL_FACE_DELAY', '0')))


def no_observe():
    return object()


NOT_CALLABLE = 42
