"""Command optimisation through the surrogate (paper, III-C, eqs. 6-8).

The reference loop is plain `torch.optim.Adam` on normalised commands x~ minimising, for each
target independently, the mean absolute distance between Hardsigmoid(MLP(x~)) and the target
over the robot's blendshapes. The batch loss is the *sum* of per-target losses, so each target's
gradient is its own and a batch solves N independent problems. Then un-normalise, round, clip
and apply the skin constraint.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from face_retarget.core.model import ModelBundle, load_model
from face_retarget.core.robot import RobotDescription

DEFAULT_STEPS = 200
DEFAULT_LR = 0.05
PROJECTIONS = ('final', 'step')


def adam_solve(
    surrogate: torch.nn.Module,
    targets: torch.Tensor,
    x0: torch.Tensor,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    projection: str = 'final',
    blendshape_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Optimise normalised commands x (N, C) from x0 so surrogate(x) approaches targets (N, B).

    `projection='final'` clips to [-1, 1] only at the end (the paper); `'step'` clamps after
    every step. `blendshape_mask` (B,) of 0/1 restricts the distance to the robot's shapes.
    Deterministic: no randomness inside.
    """
    if projection not in PROJECTIONS:
        raise ValueError(f'projection must be one of {PROJECTIONS}, got {projection!r}')
    x = x0.detach().clone().requires_grad_(True)
    targets = targets.detach()
    if blendshape_mask is None:
        weight = torch.full((targets.shape[1],), 1.0 / targets.shape[1], dtype=targets.dtype)
    else:
        weight = blendshape_mask.to(targets.dtype) / blendshape_mask.sum()
    optimiser = torch.optim.Adam([x], lr=lr)
    for _ in range(steps):
        optimiser.zero_grad(set_to_none=True)
        loss = ((surrogate(x) - targets).abs() * weight).sum()
        loss.backward()
        optimiser.step()
        if projection == 'step':
            with torch.no_grad():
                x.clamp_(-1.0, 1.0)
    return x.detach().clamp(-1.0, 1.0)


@dataclass
class Retargeter:
    """Target blendshapes -> safe integer commands, for users embedding it without ROS."""

    bundle: ModelBundle
    steps: int = DEFAULT_STEPS
    lr: float = DEFAULT_LR
    projection: str = 'final'

    @property
    def robot(self) -> RobotDescription:
        return self.bundle.robot

    @property
    def surrogate(self) -> torch.nn.Module:
        """The torch.nn.Module from normalised commands to calibrated blendshapes."""
        return self.bundle.surrogate

    @property
    def robot_default(self) -> np.ndarray:
        return self.bundle.robot_default

    def _mask(self) -> torch.Tensor:
        mask = torch.zeros(52)
        mask[torch.as_tensor(self.robot.blendshape_indices)] = 1.0
        return mask

    def initial_guess(self, n: int) -> np.ndarray:
        """Normalised start (N, C): the rest pose, as in the paper."""
        return np.repeat(self.robot.normalise(self.robot.rest)[None, :], n, axis=0)

    def solve_normalised(
        self, targets: np.ndarray, x0: np.ndarray | None = None, steps: int | None = None
    ) -> np.ndarray:
        """Unrounded normalised commands (N, C); x0 normalised (N, C) for warm starts."""
        targets = np.atleast_2d(np.asarray(targets, dtype=np.float32))
        if targets.shape[1] != 52:
            raise ValueError(f'targets must have 52 blendshapes, got {targets.shape[1]}')
        if not np.isfinite(targets).all():
            raise ValueError('targets contain NaN or inf')
        start = self.initial_guess(targets.shape[0]) if x0 is None else np.atleast_2d(x0)
        with torch.enable_grad():
            x = adam_solve(
                self.surrogate,
                torch.as_tensor(np.clip(targets, 0.0, 1.0)),
                torch.as_tensor(start, dtype=torch.float32),
                steps=self.steps if steps is None else steps,
                lr=self.lr,
                projection=self.projection,
                blendshape_mask=self._mask(),
            )
        return x.numpy().astype(np.float64)

    def to_commands(self, normalised: np.ndarray) -> np.ndarray:
        """Un-normalise, round, clip and apply the skin constraint: integer commands."""
        return self.robot.make_safe(self.robot.denormalise(normalised)).astype(np.int64)

    def solve(self, targets: np.ndarray, init: np.ndarray | None = None) -> np.ndarray:
        """(N, 52) calibrated targets -> (N, C) integer commands, safe to send."""
        x0 = None if init is None else self.robot.normalise(np.atleast_2d(init))
        return self.to_commands(self.solve_normalised(targets, x0))


def load_retargeter(
    path: str | Path, robot: RobotDescription | None = None, device: str = 'cpu'
) -> Retargeter:
    """Load a model file into a Retargeter (refuses a model for another robot)."""
    return Retargeter(load_model(path, robot=robot, device=device))
