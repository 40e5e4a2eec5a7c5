"""The Retargeter: target blendshapes -> safe integer commands, the Python API of the method.

It runs Adam through the surrogate (paper, III-C) from one or several starts, optionally with
the skin-aware second phase, on the fast kernels (`solver.fast`) or the reference loop
(`solver.reference`), then un-normalises, rounds, clips and applies the skin constraint.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from face_retarget.face.arkit import checked_blendshapes
from face_retarget.face.robot import RobotDescription
from face_retarget.method.model import ModelBundle, ModelFileError, load_model
from face_retarget.method.solver.fast import fast_adam_solve
from face_retarget.method.solver.objective import nearest_neighbour_index, surrogate_distance
from face_retarget.method.solver.reference import HeldActuators, adam_solve
from face_retarget.method.solver.settings import (
    INIT_STRATEGIES,
    KERNELS,
    PAPER_SETTINGS,
    PROJECTIONS,
)


class _Effective(NamedTuple):
    """The settings a solve runs with (every one set: __post_init__ filled the gaps)."""

    steps: int
    lr: float
    projection: str
    init: str
    skin_refine: float


@dataclass
class Retargeter:
    """Target blendshapes -> safe integer commands, for users embedding it without ROS.

    Settings left unset come from the model file's metadata['solver'].
    `init` picks the start point: 'rest' (the paper), 'mid' (mid-range, x~ = 0), 'nearest'
    (the commands of the L1-nearest training target) or 'multi' (all three, keeping per
    target the result with the lowest surrogate distance). `skin_refine` is the fraction of
    the steps spent after holding each antagonistic pair's smaller side at its min. `kernel`
    'auto' (default), 'numba' or 'torch' runs `solver.fast`'s kernels, 'reference' the plain
    `solver.reference.adam_solve` loop: the same result up to float rounding.
    """

    bundle: ModelBundle
    steps: int | None = None
    lr: float | None = None
    projection: str | None = None
    init: str | None = None
    skin_refine: float | None = None
    kernel: str = 'auto'

    def __post_init__(self) -> None:
        # Unset settings come from the model file; a file without them is solved the paper's
        # way (rest start, 200 steps, clipping at the end, no skin refinement).
        recorded: dict[str, Any] = self.bundle.metadata.get('solver') or {}
        paper = PAPER_SETTINGS
        if self.steps is None:
            self.steps = int(recorded.get('steps', paper['steps']))
        if self.lr is None:
            self.lr = float(recorded.get('lr', paper['lr']))
        if self.projection is None:
            self.projection = str(recorded.get('projection', paper['projection']))
        if self.init is None:
            self.init = str(recorded.get('init', paper['init']))
        if self.skin_refine is None:
            self.skin_refine = float(recorded.get('skin_refine', paper['skin_refine']))
        if not 0.0 <= self.skin_refine <= 1.0:
            raise ValueError(f'skin_refine must be in [0, 1], got {self.skin_refine}')
        if self.init not in INIT_STRATEGIES:
            raise ValueError(f'init must be one of {INIT_STRATEGIES}, got {self.init!r}')
        if self.projection not in PROJECTIONS:
            raise ValueError(f'projection must be one of {PROJECTIONS}, got {self.projection!r}')
        if self.steps < 0:
            raise ValueError(f'steps must be >= 0, got {self.steps}')
        if self.kernel not in KERNELS:
            raise ValueError(f'kernel must be one of {KERNELS}, got {self.kernel!r}')

    def _effective(self) -> _Effective:
        """The settings now; ValueError if one was set back to None after construction."""
        steps, lr, projection, init, refine = (
            self.steps, self.lr, self.projection, self.init, self.skin_refine)
        if steps is None or lr is None or projection is None or init is None or refine is None:
            raise ValueError('a Retargeter setting was set to None after construction')
        return _Effective(steps, lr, projection, init, refine)

    @property
    def robot(self) -> RobotDescription:
        """The robot description of the model file."""
        return self.bundle.robot

    @property
    def surrogate(self) -> torch.nn.Module:
        """The torch.nn.Module from normalised commands to calibrated blendshapes."""
        return self.bundle.surrogate

    @property
    def robot_default(self) -> NDArray[np.float64]:
        """(52,) the robot's raw resting read-out recorded in the model file."""
        return self.bundle.robot_default

    def initial_guess(
        self, targets: ArrayLike | int, strategy: str | None = None
    ) -> NDArray[np.float64]:
        """Normalised start (N, C) for one strategy ('rest', 'mid' or 'nearest').

        `targets` may be a count N for the target-independent 'rest' and 'mid' starts.
        """
        strategy = self._effective().init if strategy is None else strategy
        n = (int(targets) if isinstance(targets, (int, np.integer))
             else int(np.atleast_2d(targets).shape[0]))
        c = self.robot.num_actuators
        if strategy == 'rest':
            return np.repeat(self.robot.normalise(self.robot.rest)[None, :], n, axis=0)
        if strategy == 'mid':
            return np.zeros((n, c))
        if strategy == 'nearest':
            if isinstance(targets, (int, np.integer)):
                raise ValueError("the 'nearest' start needs the targets, not only their count")
            train = self.bundle.extra_state.get('train_set')
            if not train:
                raise ValueError("this model file has no training set: use init 'rest' or 'mid'")
            idx = nearest_neighbour_index(
                train['y'].numpy(), checked_blendshapes(targets), self.robot.blendshape_indices)
            start: NDArray[np.float64] = train['x'].numpy()[idx].astype(np.float64)
            return start
        raise ValueError(f"no single start for strategy {strategy!r}; use 'rest', 'mid' or 'nearest'")

    @property
    def device(self) -> torch.device:
        """The torch device the surrogate lives on."""
        return next(self.surrogate.parameters()).device

    def _adam(self, targets: NDArray[np.float32], start: NDArray[np.float64], steps: int,
              keep: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
        """Adam from `start`; where `keep` is False the actuator is held at its min (x~ = -1).

        The fast kernels run the same update rules as the `adam_solve` reference loop
        without per-step framework overhead.
        """
        dev = self.device
        settings = self._effective()
        mask = torch.as_tensor(self.robot.blendshape_mask, device=dev)
        targets_t = torch.as_tensor(targets, device=dev)
        start_t = torch.as_tensor(start, dtype=torch.float32, device=dev)
        if self.kernel != 'reference':
            keep_t = None if keep is None else torch.as_tensor(keep)
            x = fast_adam_solve(self.surrogate, targets_t, start_t, steps=steps, lr=settings.lr,
                                projection=settings.projection, blendshape_mask=mask,
                                keep=keep_t, kernel=self.kernel)
        else:
            surrogate = self.surrogate if keep is None else HeldActuators(
                self.surrogate, torch.as_tensor(keep, device=dev))
            with torch.enable_grad():
                x = adam_solve(surrogate, targets_t, start_t, steps=steps, lr=settings.lr,
                               projection=settings.projection, blendshape_mask=mask)
        return x.cpu().numpy().astype(np.float64)

    def _solve_from(
        self, targets: NDArray[np.float32], start: NDArray[np.float64], steps: int
    ) -> NDArray[np.float64]:
        """Adam from `start`, then (skin_refine) again with each pair's smaller side held at min.

        Without the second phase the optimiser freely uses both sides of an antagonistic pair
        (the surrogate never saw that), and the skin constraint applied afterwards then changes
        the face it found. Holding the losing side at its min and re-optimising the rest lets
        the winner and the other actuators compensate; the skin constraint is then a no-op.
        """
        skin_refine = self._effective().skin_refine
        refine = round(steps * skin_refine) if self.robot.antagonistic_pairs else 0
        x = self._adam(targets, start, steps - refine)
        if refine == 0:
            return x
        keep = np.ones_like(x, dtype=bool)
        for i, j in self.robot.antagonistic_pairs:
            i_loses = x[:, i] < x[:, j]
            keep[:, i] &= ~i_loses
            keep[:, j] &= i_loses
        x = self._adam(targets, np.where(keep, x, -1.0), refine, keep=keep)
        return np.where(keep, x, -1.0)

    def solve_normalised(
        self, targets: ArrayLike, x0: ArrayLike | None = None, steps: int | None = None
    ) -> NDArray[np.float64]:
        """Unrounded normalised commands (N, C); x0 normalised (N, C) for warm starts."""
        settings = self._effective()
        targets = checked_blendshapes(targets)
        steps = settings.steps if steps is None else steps
        if x0 is not None:
            return self._solve_from(targets, np.atleast_2d(x0), steps)
        if settings.init != 'multi':
            return self._solve_from(targets, self.initial_guess(targets), steps)
        # Several starts solved in one batch (rows are independent problems, so stacking them
        # changes nothing but the batch size), then per target the lowest surrogate distance.
        starts = ['rest', 'mid'] + (['nearest'] if self.bundle.extra_state.get('train_set') else [])
        n, k = targets.shape[0], len(starts)
        x = self._solve_from(
            np.tile(targets, (k, 1)),
            np.concatenate([self.initial_guess(targets, s) for s in starts]),
            steps,
        )
        dist = surrogate_distance(self.surrogate, x, np.tile(targets, (k, 1)),
                                  self.robot.blendshape_mask).reshape(k, n)
        best: NDArray[np.float64] = x.reshape(k, n, -1)[dist.argmin(axis=0), np.arange(n)]
        return best

    def to_commands(self, normalised: ArrayLike) -> NDArray[np.int64]:
        """Un-normalise, round, clip and apply the skin constraint: integer commands."""
        return self.robot.make_safe(self.robot.denormalise(normalised)).astype(np.int64)

    def solve(self, targets: ArrayLike, init: ArrayLike | None = None) -> NDArray[np.int64]:
        """(N, 52) calibrated targets -> (N, C) integer commands, safe to send.

        `init` (N, C) in actuator units is a warm start (e.g. the previous frame's commands).
        """
        x0 = None if init is None else self.robot.normalise(np.atleast_2d(init))
        return self.to_commands(self.solve_normalised(targets, x0))


def load_retargeter(
    path: str | Path, robot: RobotDescription | None = None, device: str = 'cpu'
) -> Retargeter:
    """Load a model file into a Retargeter (refuses a model for another robot)."""
    bundle = load_model(path, robot=robot, device=device)
    try:
        return Retargeter(bundle)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f'{path}: bad solver settings in the model file: {exc}') from None
