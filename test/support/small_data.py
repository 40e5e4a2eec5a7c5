"""A small collection of the default robot's virtual face, read in memory (no bag), for tests
that train a surrogate in seconds."""

from __future__ import annotations

import numpy as np

from face_retarget.data.collection import read_robot_default
from face_retarget.data.dataset import CollectionData
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face


def small_collection(n: int = 400, seed: int = 0) -> CollectionData:
    """n random skin-safe commands and the virtual face's readings of them."""
    robot = load_robot()
    face = make_virtual_face(robot, seed=seed)
    default = read_robot_default(face, robot)
    commands = robot.sample_commands(np.random.default_rng(seed), n)
    return CollectionData(commands, face.observe(commands), default, robot, ('memory',), seed)
