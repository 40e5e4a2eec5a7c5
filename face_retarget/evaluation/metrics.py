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
from numpy.typing import ArrayLike, NDArray

SIGMA_FLOOR_FRACTION = 0.1
CI_Z = 1.96


@dataclass(frozen=True)
class MeanCI:
    """A mean with the half-width of its 95% confidence interval, over n values."""

    mean: float
    ci: float       # half-width of the 95% confidence interval: 1.96 s / sqrt(n)
    n: int

    def __str__(self) -> str:
        return f'{self.mean:.3f} ± {self.ci:.3f}'


def mean_ci(values: ArrayLike) -> MeanCI:
    """Mean and 1.96 s / sqrt(n) with s the sample standard deviation (ddof=1)."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    if flat.size == 0:
        raise ValueError('no values to average')
    if not np.isfinite(flat).all():
        raise ValueError('values contain NaN or inf')
    n = flat.size
    s = float(flat.std(ddof=1)) if n > 1 else 0.0
    return MeanCI(float(flat.mean()), float(CI_Z * s / np.sqrt(n)), n)


def _check_pair(observed: ArrayLike, targets: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    obs = np.atleast_2d(np.asarray(observed, dtype=np.float64))
    tgt = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    if obs.shape != tgt.shape:
        raise ValueError(f'observed {obs.shape} and targets {tgt.shape} differ in shape')
    return obs, tgt


def _select(a: NDArray[np.float64], indices: ArrayLike | None) -> NDArray[np.float64]:
    return a if indices is None else a[:, np.asarray(indices, dtype=np.int64)]


def blendshape_distance(
    observed: ArrayLike, targets: ArrayLike, indices: ArrayLike | None = None
) -> NDArray[np.float64]:
    """BD per sample (N,): sum of |observed - target| over the blendshapes in `indices`."""
    obs, tgt = _check_pair(observed, targets)
    distance: NDArray[np.float64] = np.abs(_select(obs, indices) - _select(tgt, indices)).sum(axis=1)
    return distance


def wbd_weights(
    train_targets: ArrayLike, indices: ArrayLike | None = None,
    floor_fraction: float = SIGMA_FLOOR_FRACTION,
) -> NDArray[np.float64]:
    """Weights mean(sigma) / max(sigma_i, floor * mean(sigma)) over the selected blendshapes."""
    sel = _select(np.atleast_2d(np.asarray(train_targets, dtype=np.float64)), indices)
    if sel.shape[0] < 2:
        raise ValueError('need at least 2 training targets to estimate blendshape spread')
    sigma = sel.std(axis=0)
    mean_sigma = float(sigma.mean())
    if mean_sigma <= 0:
        raise ValueError('training targets do not vary: cannot weight blendshapes')
    weights: NDArray[np.float64] = mean_sigma / np.maximum(sigma, floor_fraction * mean_sigma)
    return weights


def weighted_blendshape_distance(
    observed: ArrayLike, targets: ArrayLike, weights: ArrayLike,
    indices: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """wBD per sample (N,): sum of weights_i |observed_i - target_i| (weights from wbd_weights)."""
    obs, tgt = _check_pair(observed, targets)
    err = np.abs(_select(obs, indices) - _select(tgt, indices))
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (err.shape[1],):
        raise ValueError(f'{w.shape[0]} weights for {err.shape[1]} blendshapes')
    distance: NDArray[np.float64] = err @ w
    return distance
