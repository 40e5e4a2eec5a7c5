"""Training configurations and the grids searched over them (paper, III-B).

The paper determined "hyperparameters for model architecture and training ... by performing a
grid search to minimize the validation loss". Each grid here is a full product over the
paper's axes (hidden size, depth, learning rate, batch), so a report can say exactly which
grid was searched (`describe_grid`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Any

MIN_IMPROVEMENT = 0.01     # a 1% lower validation loss counts as progress for the patience


@dataclass(frozen=True)
class TrainConfig:
    """One training run's architecture and optimiser settings (a grid point)."""

    hidden: int = 256
    depth: int = 3
    lr: float = 1e-3
    batch: int = 256
    activation: str = 'silu'
    # A cap only: early stopping decides the length (the best epoch is recorded per config).
    max_epochs: int = 600
    plateau_patience: int = 40      # the paper: lr x0.1 after a 40-epoch plateau
    early_stop_patience: int = 60   # longer than the plateau, so a decay gets its chance
    plateau_factor: float = 0.1
    # Progress, for both patiences, is a validation loss MIN_IMPROVEMENT (relative) below the
    # best so far; the best weights are still kept on any improvement.
    min_improvement: float = MIN_IMPROVEMENT

    def label(self) -> str:
        """Short name for progress lines: width, depth, learning rate, batch."""
        return f'h{self.hidden} d{self.depth} lr{self.lr:g} b{self.batch}'


AXES = ('hidden', 'depth', 'lr', 'batch')
# Each grid: the values of each axis, searched as their full product. The default is small so
# that 20k samples train in minutes on 2 CPU cores; `--grid wide` searches more.
GRID_AXES: dict[str, dict[str, tuple[Any, ...]]] = {
    'tiny': {'hidden': (64,), 'depth': (2,), 'lr': (3e-3,), 'batch': (256,)},
    # one of small's points alone: many models (the learning curves) in the time of a few
    'fast': {'hidden': (128,), 'depth': (3,), 'lr': (3e-3,), 'batch': (256,)},
    # two configurations, one per worker: measured on 3000 samples with early stopping, lr
    # 0.003 reached the lowest validation loss at h128 and stopped earliest at h256
    'small': {'hidden': (128, 256), 'depth': (3,), 'lr': (3e-3,), 'batch': (256,)},
    'medium': {'hidden': (128, 256), 'depth': (2, 3), 'lr': (1e-3, 3e-3), 'batch': (128, 256)},
    'wide': {'hidden': (128, 256, 512), 'depth': (2, 3, 4), 'lr': (1e-3, 3e-3),
             'batch': (128, 256)},
}
INVERSE_GRID_AXES: dict[str, dict[str, tuple[Any, ...]]] = {
    'tiny': GRID_AXES['tiny'],
    'fast': {'hidden': (256,), 'depth': (3,), 'lr': (1e-3,), 'batch': (256,)},
    'small': {'hidden': (256,), 'depth': (3,), 'lr': (1e-3,), 'batch': (256,)},
    'medium': {'hidden': (128, 256), 'depth': (2, 3), 'lr': (1e-3,), 'batch': (256,)},
    'wide': {'hidden': (128, 256, 512), 'depth': (2, 3), 'lr': (1e-3, 3e-3), 'batch': (256,)},
}


def _product(axes: dict[str, tuple[Any, ...]]) -> list[dict[str, Any]]:
    return [dict(zip(AXES, values)) for values in itertools.product(*(axes[a] for a in AXES))]


GRIDS: dict[str, list[dict[str, Any]]] = {n: _product(a) for n, a in GRID_AXES.items()}
INVERSE_GRIDS: dict[str, list[dict[str, Any]]] = {n: _product(a) for n, a in INVERSE_GRID_AXES.items()}


def grid_configs(name: str, base: TrainConfig | None = None, inverse: bool = False) -> list[TrainConfig]:
    """The TrainConfigs of a named grid ('tiny', 'small', 'medium', 'wide') on top of `base`."""
    grids = INVERSE_GRIDS if inverse else GRIDS
    if name not in grids:
        raise ValueError(f'unknown grid {name!r}; choose from {sorted(grids)}')
    base = base or TrainConfig()
    return [replace(base, **entry) for entry in grids[name]]


def describe_grid(name: str, inverse: bool = False) -> str:
    """'hidden {128, 256} x depth {3} x ...': the axes a named grid searched."""
    axes = (INVERSE_GRID_AXES if inverse else GRID_AXES)[name]
    return ' x '.join(f'{a} {{{", ".join(f"{v:g}" for v in axes[a])}}}' for a in AXES)
