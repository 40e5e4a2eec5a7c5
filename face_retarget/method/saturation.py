"""Dead outputs: a Hardsigmoid output saturated on every training input, and its repair.

Hardsigmoid's gradient is zero outside [-3, 3]. An output whose logit leaves that band on
every training sample predicts one constant (0 or 1) and no gradient can bring it back, even
where its targets vary: a blendshape the model never predicts. It happens to distilled
students of small collections, whose pseudo-labels of a sparse shape (a squint, off most of
the time) are mostly 0 and push its logit down until it dies.

The repair refits only the dead rows of the output layer on the network's frozen last-layer
features, starting where the row predicts its targets' mean (inside the live band), with the
training loop's own loss and early stopping. Every other output keeps its weights, so a model
without a dead output is exactly the model it was. A refit is kept only where it predicts the
validation targets better than the constant did.

The additive teachers (`method.distillation`) avoid the same trap with a leaky slope in
training. The surrogate keeps the paper's training and is repaired after it instead: a leak
would change every surrogate, where this touches only the outputs that died.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, cast

import numpy as np
import torch
from torch import nn

from face_retarget.method.grids import TrainConfig
from face_retarget.method.model import SurrogateMLP

# Hardsigmoid(z) = clip(z / 6 + 1/2, 0, 1): flat (zero gradient) for |z| >= 3.
SATURATION = 3.0
# A saturated output is dead when its constant misses the training targets by more than this
# mean absolute error: above the read-out noise of a shape the face does not make (up to 0.008
# on the virtual faces' shapes that no actuator moves), far below a real shape's signal.
DEAD_OUTPUT_MAE = 0.01

__all__ = ['DEAD_OUTPUT_MAE', 'RefitOutput', 'dead_outputs', 'refit_dead_outputs']


class _Trained(Protocol):
    model: nn.Module
    epochs: int


# method.training.train_network; an argument, because training calls this module
TrainLoop = Callable[..., _Trained]


@dataclass(frozen=True)
class RefitOutput:
    """One dead output and what its refit did (a model file records these)."""

    index: int
    level: float                # the constant it predicted: 0 or 1
    val_mae_dead: float         # its validation MAE before the refit
    val_mae_refit: float        # and after
    epochs: int
    kept: bool

    def as_metadata(self) -> dict[str, Any]:
        """JSON-ready, for metadata['training']['dead_outputs']."""
        return {'index': self.index, 'level': self.level,
                'val_mae_dead': round(self.val_mae_dead, 5),
                'val_mae_refit': round(self.val_mae_refit, 5),
                'epochs': self.epochs, 'kept': self.kept}


def dead_outputs(model: SurrogateMLP, x: np.ndarray, y: np.ndarray,
                 tolerance: float = DEAD_OUTPUT_MAE) -> list[tuple[int, float]]:
    """(output, constant level) for each output saturated on every row of `x` whose constant
    misses `y` by more than `tolerance` (mean absolute error)."""
    if x.shape[0] == 0:
        raise ValueError('no training inputs to look for dead outputs on')
    with torch.no_grad():
        z = model.logits(torch.as_tensor(x, dtype=torch.float32)).numpy()
    dead = []
    for level, saturated in ((0.0, (z <= -SATURATION).all(axis=0)),
                             (1.0, (z >= SATURATION).all(axis=0))):
        missed = np.abs(y - level).mean(axis=0) > tolerance
        dead += [(int(j), level) for j in np.flatnonzero(saturated & missed)]
    return sorted(dead)


class _Readout(nn.Module):
    """Hardsigmoid(W h + b) on fixed features h: the dead rows, trained alone."""

    def __init__(self, hidden: int, means: np.ndarray) -> None:
        super().__init__()
        self.linear = nn.Linear(hidden, means.size)
        with torch.no_grad():
            self.linear.weight.zero_()
            # Hardsigmoid(b) = mean: the start predicts the targets' mean, gradient alive.
            bias = np.clip(6.0 * means - 3.0, -SATURATION + 0.5, SATURATION - 0.5)
            self.linear.bias.copy_(torch.as_tensor(bias, dtype=torch.float32))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return nn.functional.hardsigmoid(self.linear(h))


def refit_dead_outputs(
    model: SurrogateMLP, data: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    config: TrainConfig, train: TrainLoop, *, seed: int = 0,
    tolerance: float = DEAD_OUTPUT_MAE,
) -> list[RefitOutput]:
    """Find `model`'s dead outputs on the training rows of `data` (x_train, y_train, x_val,
    y_val) and refit their output rows in place with `train` (the training loop) under
    `config`; returns what was done, one record per dead output (empty: nothing changed)."""
    x_train, y_train, x_val, y_val = data
    dead = dead_outputs(model, x_train, y_train, tolerance)
    if not dead:
        return []
    rows = np.array([j for j, _ in dead])
    with torch.no_grad():
        h_train = model.features(torch.as_tensor(x_train, dtype=torch.float32)).numpy()
        h_val = model.features(torch.as_tensor(x_val, dtype=torch.float32)).numpy()
    readout = _Readout(h_train.shape[1], y_train[:, rows].mean(axis=0))
    result = train(readout, h_train, y_train[:, rows], h_val, y_val[:, rows], config, seed=seed)
    fitted = cast(_Readout, result.model)
    with torch.no_grad():
        refit = fitted(torch.as_tensor(h_val)).numpy()
    records = []
    for k, (j, level) in enumerate(dead):
        before = float(np.abs(y_val[:, j] - level).mean())
        after = float(np.abs(y_val[:, j] - refit[:, k]).mean())
        kept = after < before
        if kept:
            with torch.no_grad():
                model.output.weight[j] = fitted.linear.weight[k]
                model.output.bias[j] = fitted.linear.bias[k]
        records.append(RefitOutput(j, level, before, after, result.epochs, kept))
    return records
