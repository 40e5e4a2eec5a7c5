"""The solver's learning rate chosen by measurement, the way the paper chose its own (III-C):
each candidate solves the same tuning targets, and the lowest mean surrogate distance d
(eq. 6) wins. d involves only the surrogate, never the face, so `train` can choose before any
face is at hand; the evaluation's closed-loop sweep then checks the choice on the face.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from face_retarget.method.solver.objective import surrogate_distance
from face_retarget.method.solver.retargeter import Retargeter

# Rates `train` tries for the shipped solver (the evaluation's sweep uses the same ones).
LR_CANDIDATES = (0.01, 0.02, 0.05, 0.1, 0.2)
TUNING_TARGETS = 256

# What a candidate's solution of (N, 52) targets is scored on: (N, C) in [-1, 1].
Solution = Callable[[Retargeter, NDArray[np.float64]], NDArray[np.float64]]


def sent_solution(retargeter: Retargeter, targets: NDArray[np.float64]) -> NDArray[np.float64]:
    """The commands the solver would send (rounded, skin rule kept), normalised."""
    return np.asarray(retargeter.robot.normalise(retargeter.solve(targets)), dtype=np.float64)


class LrChoice(NamedTuple):
    """A chosen learning rate and how: (lr, mean d) per candidate, on how many targets."""

    lr: float
    rows: list[tuple[float, float]]
    tuning_targets: int

    def describe(self) -> str:
        """One phrase for reports."""
        tried = ', '.join(f'{lr:g}: {d:.4f}' for lr, d in self.rows)
        return (f'lr {self.lr:g}, the lowest mean surrogate distance d on '
                f'{self.tuning_targets} targets of the candidates ({tried})')

    def as_metadata(self) -> dict[str, object]:
        """What a model file records of the choice (metadata['training']['solver_lr_choice'])."""
        return {'rule': 'lowest mean surrogate distance of the solution',
                'lr': self.lr, 'tuning_targets': self.tuning_targets,
                'rows': [{'lr': lr, 'surrogate_distance': d} for lr, d in self.rows]}


def choose_lr(
    retargeter: Retargeter, tuning_targets: ArrayLike,
    candidates: tuple[float, ...] = LR_CANDIDATES, limit: int = TUNING_TARGETS,
    solution: Solution = sent_solution,
) -> LrChoice:
    """The candidate rate with the lowest mean d of `solution` on up to `limit` of the
    targets (evenly spread); `retargeter` keeps every other setting."""
    targets = np.atleast_2d(np.asarray(tuning_targets, dtype=np.float64))
    if targets.shape[0] == 0:
        raise ValueError('need tuning targets to choose the learning rate')
    if not candidates or min(candidates) <= 0:
        raise ValueError(f'learning-rate candidates must be positive, got {candidates}')
    pick = np.unique(np.linspace(0, targets.shape[0] - 1, min(limit, targets.shape[0]))
                     .round().astype(np.int64))
    targets = targets[pick]
    mask = retargeter.robot.blendshape_mask
    rows = []
    for lr in candidates:
        solver = dataclasses.replace(retargeter, lr=float(lr))
        x = solution(solver, targets)
        rows.append((float(lr), float(surrogate_distance(solver.surrogate, x, targets,
                                                         mask).mean())))
    best = min(rows, key=lambda row: row[1])[0]
    return LrChoice(best, rows, int(targets.shape[0]))
