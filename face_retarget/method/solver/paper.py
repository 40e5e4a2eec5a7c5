"""The paper's own recipe (III-C) as it is written, to score beside the shipped default.

Rest start, 200 Adam steps, clipping only at the end, no skin phase. The paper gives no number
for the learning rate: it "is determined by trying out different values to select the one that
minimizes d" (eq. 6, the surrogate distance). `paper_retargeter` does that: it solves a few
tuning targets with each candidate rate and keeps the one with the lowest mean d. The tuning
targets are training targets: d involves only the surrogate, never the face or a test target.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import DEFAULT_STEPS
from face_retarget.method.solver.tuning import choose_lr

PAPER_LR_CANDIDATES = (0.001, 0.003, 0.01, 0.03, 0.05, 0.1, 0.3)
PAPER_TUNING_TARGETS = 256


class PaperTuning(NamedTuple):
    """The paper-recipe Retargeter and how its learning rate was chosen: (lr, mean d) rows."""

    retargeter: Retargeter
    rows: list[tuple[float, float]]
    tuning_targets: int

    @property
    def lr(self) -> float:
        """The chosen learning rate."""
        return float(self.retargeter.lr or 0.0)

    def describe(self) -> str:
        """One sentence for reports."""
        tried = ', '.join(f'{lr:g}: {d:.4f}' for lr, d in self.rows)
        return (f'rest start, {self.retargeter.steps} steps, clipped at the end, '
                f'no skin phase; lr {self.lr:g}, the lowest mean surrogate distance d on '
                f'{self.tuning_targets} training targets of the candidates ({tried})')


def _clipped_at_the_end(retargeter: Retargeter,
                        targets: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.clip(retargeter.solve_normalised(targets), -1.0, 1.0)   # the paper clips at the end


def paper_retargeter(
    retargeter: Retargeter, tuning_targets: ArrayLike,
    candidates: tuple[float, ...] = PAPER_LR_CANDIDATES, limit: int = PAPER_TUNING_TARGETS,
) -> PaperTuning:
    """A copy of `retargeter` solving the paper's way, its learning rate chosen by d."""
    base = dataclasses.replace(retargeter, init='rest', steps=DEFAULT_STEPS, projection='final',
                               skin_refine=0.0)
    try:
        choice = choose_lr(base, tuning_targets, candidates, limit, _clipped_at_the_end)
    except ValueError as exc:
        raise ValueError(f"the paper recipe's learning rate: {exc}") from None
    return PaperTuning(dataclasses.replace(base, lr=choice.lr), choice.rows, choice.tuning_targets)
