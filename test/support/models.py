"""Model files for the tests that need a solve to fail for real.

`truncated_train_set_model` writes a model file that loads (format, robot, surrogate all
intact) but whose nearest-neighbour training set is inconsistent: it holds more targets than
commands, as a file cut short or edited by hand would. Its solver settings start from the
nearest training target ('nearest'), so a target nearest to one of the orphan targets makes
the solve raise IndexError inside the Retargeter, while a target nearest to an intact row
solves normally.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from face_retarget.face.robot import RobotDescription
from face_retarget.method.model import ModelBundle, SurrogateMLP, save_model

INTACT = 0.1    # every blendshape of a target that solves
ORPHAN = 0.9    # every blendshape of a target whose solve fails


def truncated_train_set_model(path: Path, robot: RobotDescription, rows: int = 8) -> Path:
    torch.manual_seed(0)
    surrogate = SurrogateMLP(robot.num_actuators, hidden=16, depth=1).eval()
    targets = np.concatenate([np.full((rows, 52), INTACT), np.full((rows, 52), ORPHAN)])
    commands = np.zeros((rows, robot.num_actuators))  # only the first half has commands
    bundle = ModelBundle(
        surrogate, robot, np.zeros(52),
        metadata={'solver': {'init': 'nearest', 'steps': 5}},
        extra_state={'train_set': {'x': torch.as_tensor(commands, dtype=torch.float32),
                                   'y': torch.as_tensor(targets, dtype=torch.float32)}},
    )
    save_model(path, bundle)
    return path


def intact_target() -> np.ndarray:
    return np.full(52, INTACT)


def orphan_target() -> np.ndarray:
    return np.full(52, ORPHAN)
