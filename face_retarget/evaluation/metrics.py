"""Blendshape-level error metrics (paper, IV-B): BD, wBD and their 95% confidence intervals.

BD (blendshape distance) of one sample is the sum over the robot's blendshapes of the absolute
error between the face's calibrated reading and the target.

wBD weights blendshape i by ``mean(sigma) / sigma_i`` where sigma_i is the standard deviation
of blendshape i over the ground-truth *training* targets (the robot's calibrated readings).
The paper's sentence ("weight the error for each blendshape by their standard deviation as
opposite to the summation of standard deviations") is ambiguous; we read it as "divide by the
blendshape's own spread, normalised so that the weights average to about 1", which makes a
shape that barely moves count as much as one that moves a lot. Shapes that no actuator
reaches have sigma of camera-noise size only, which would give them huge weights that measure
noise, not retargeting: sigma_i is therefore floored at SIGMA_FLOOR_FRACTION * mean(sigma), so
no weight exceeds 1 / SIGMA_FLOOR_FRACTION.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIGMA_FLOOR_FRACTION = 0.1
CI_Z = 1.96


@dataclass(frozen=True)
class MeanCI:
    mean: float
    ci: float       # half-width of the 95% confidence interval: 1.96 s / sqrt(n)
    n: int

    def __str__(self) -> str:
        return f'{self.mean:.3f} ± {self.ci:.3f}'


def mean_ci(values: np.ndarray) -> MeanCI:
    """Mean and 1.96 s / sqrt(n) with s the sample standard deviation (ddof=1)."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        raise ValueError('no values to average')
    if not np.isfinite(values).all():
        raise ValueError('values contain NaN or inf')
    n = values.size
    s = float(values.std(ddof=1)) if n > 1 else 0.0
    return MeanCI(float(values.mean()), CI_Z * s / np.sqrt(n), n)


def _check_pair(observed: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    observed = np.atleast_2d(np.asarray(observed, dtype=np.float64))
    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    if observed.shape != targets.shape:
        raise ValueError(f'observed {observed.shape} and targets {targets.shape} differ in shape')
    return observed, targets


def _select(a: np.ndarray, indices: np.ndarray | None) -> np.ndarray:
    return a if indices is None else a[:, np.asarray(indices, dtype=np.int64)]


def blendshape_distance(
    observed: np.ndarray, targets: np.ndarray, indices: np.ndarray | None = None
) -> np.ndarray:
    """BD per sample (N,): sum of |observed - target| over the blendshapes in `indices`."""
    observed, targets = _check_pair(observed, targets)
    return np.abs(_select(observed, indices) - _select(targets, indices)).sum(axis=1)


def wbd_weights(
    train_targets: np.ndarray, indices: np.ndarray | None = None,
    floor_fraction: float = SIGMA_FLOOR_FRACTION,
) -> np.ndarray:
    """Weights mean(sigma) / max(sigma_i, floor * mean(sigma)) over the selected blendshapes."""
    sel = _select(np.atleast_2d(np.asarray(train_targets, dtype=np.float64)), indices)
    if sel.shape[0] < 2:
        raise ValueError('need at least 2 training targets to estimate blendshape spread')
    sigma = sel.std(axis=0)
    mean_sigma = float(sigma.mean())
    if mean_sigma <= 0:
        raise ValueError('training targets do not vary: cannot weight blendshapes')
    return mean_sigma / np.maximum(sigma, floor_fraction * mean_sigma)


def weighted_blendshape_distance(
    observed: np.ndarray, targets: np.ndarray, weights: np.ndarray,
    indices: np.ndarray | None = None,
) -> np.ndarray:
    """wBD per sample (N,): sum of weights_i |observed_i - target_i| (weights from wbd_weights)."""
    observed, targets = _check_pair(observed, targets)
    err = np.abs(_select(observed, indices) - _select(targets, indices))
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (err.shape[1],):
        raise ValueError(f'{weights.shape[0]} weights for {err.shape[1]} blendshapes')
    return err @ weights
