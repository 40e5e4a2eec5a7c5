"""Blendshape-level error metrics (paper, IV-B): BD, wBD and their 95% confidence intervals.

Intervals: independent targets (a robot test split) get the plain 1.96 s / sqrt(n). The frames
of a recorded take are not independent (60 Hz video: neighbours are nearly the same), so a
take gets a circular block bootstrap over time: blocks of `block_seconds` (at least 1 s),
resampled with a fixed seed; the half-width is 1.96 x the spread of the resampled means.
Two methods scored on the same targets are compared by the ratio of their means, with a paired
percentile bootstrap (`IntervalRule.ratio_interval`): both resampled with the same indices, so
what the targets share (a hard stretch of a take) cancels and only the difference is judged.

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

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

SIGMA_FLOOR_FRACTION = 0.1
CI_Z = 1.96
NORMAL_CI = 'normal'                    # 1.96 s / sqrt(n): independent targets
BLOCK_BOOTSTRAP_CI = 'block_bootstrap'  # blocks of frames over time: a recording
DEFAULT_BLOCK_SECONDS = 5.0             # a few expressions' worth of a take
MIN_BLOCK_SECONDS = 1.0                 # the floor: a second of video is one moment
BOOTSTRAP_RESAMPLES = 2000
PAIRED_BOOTSTRAP_CI = 'paired_bootstrap'               # ratio of two methods, targets resampled
PAIRED_BLOCK_BOOTSTRAP_CI = 'paired_block_bootstrap'   # ... in blocks over time: a recording
MIN_BLOCKS = 2                          # one block resamples to itself: no interval at all


@dataclass(frozen=True)
class MeanCI:
    """A mean with the half-width of its 95% confidence interval, over n values."""

    mean: float
    ci: float       # half-width of the 95% confidence interval (see `method`)
    n: int
    method: str = NORMAL_CI

    def __str__(self) -> str:
        return f'{self.mean:.3f} ± {self.ci:.3f}'


@dataclass(frozen=True)
class RatioCI:
    """mean(numerator) / mean(denominator) over the same targets, with its 95% interval."""

    ratio: float
    low: float
    high: float
    n: int
    method: str = PAIRED_BOOTSTRAP_CI

    def __str__(self) -> str:
        return f'{self.ratio:.3f} [{self.low:.3f}, {self.high:.3f}]'

    def to_json(self) -> dict[str, float | int | str]:
        """The figures as a JSON object."""
        return {'ratio': self.ratio, 'low': self.low, 'high': self.high, 'n': self.n,
                'ci_method': self.method}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> RatioCI:
        """A RatioCI back from `to_json`'s object."""
        return cls(float(data['ratio']), float(data['low']), float(data['high']), int(data['n']),
                   str(data['ci_method']))

    def verdict(self, bound: float) -> str:
        """Where the interval lies against `bound` (a goal: ratio <= bound)."""
        if self.high <= bound:
            return f'the whole interval is at or below {bound:g}'
        if self.low > bound:
            return f'the whole interval is above {bound:g}'
        return f'the interval holds {bound:g}: these targets cannot tell'


class IntervalError(ValueError):
    """No honest interval can be given for these values (say, a take shorter than a block)."""


@dataclass(frozen=True)
class IntervalRule:
    """How a set of targets gets its intervals: plain (independent) or a block bootstrap.

    `times` (seconds, one per target, increasing) mark the targets as frames of a recording;
    without them the targets are independent.
    """

    times: tuple[float, ...] | None = None
    block_seconds: float = DEFAULT_BLOCK_SECONDS
    resamples: int = BOOTSTRAP_RESAMPLES
    seed: int = 0

    def __post_init__(self) -> None:
        if self.block_seconds < MIN_BLOCK_SECONDS:
            raise ValueError(f'bootstrap blocks must be at least {MIN_BLOCK_SECONDS:g} s, got '
                             f'{self.block_seconds:g} s')
        if self.resamples < 100:
            raise ValueError(f'need at least 100 bootstrap resamples, got {self.resamples}')

    @classmethod
    def recording(cls, times: ArrayLike, block_seconds: float = DEFAULT_BLOCK_SECONDS,
                  what: str = 'the take') -> IntervalRule:
        """The rule for frames at `times`; IntervalError if they span fewer than two blocks."""
        t = np.asarray(times, dtype=np.float64).ravel()
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise IntervalError(f'{what}: frame times must increase (got {t.size} frame(s))')
        span = float(t[-1] - t[0])
        if span < MIN_BLOCKS * block_seconds:
            raise IntervalError(
                f'{what} spans {span:.1f} s of evaluated frames, shorter than {MIN_BLOCKS} '
                f'bootstrap blocks of {block_seconds:g} s: too short for an interval over time '
                '(record a longer take or pass a shorter --block-seconds, at least '
                f'{MIN_BLOCK_SECONDS:g})')
        return cls(tuple(float(v) for v in t), block_seconds)

    @property
    def method(self) -> str:
        """NORMAL_CI or BLOCK_BOOTSTRAP_CI."""
        return NORMAL_CI if self.times is None else BLOCK_BOOTSTRAP_CI

    def block_frames(self) -> int:
        """Frames per block: block_seconds over the median frame spacing (1 if independent)."""
        if self.times is None:
            return 1
        spacing = float(np.median(np.diff(np.asarray(self.times))))
        return max(1, int(np.ceil(self.block_seconds / spacing - 1e-9)))

    def describe(self, n: int) -> str:
        """One phrase for reports: the method and the sample count."""
        if self.times is None:
            return f'{n} independent targets, 95% CI 1.96 s / sqrt(n)'
        return (f'{n} frames over {self.times[-1] - self.times[0]:.0f} s, 95% CI by circular '
                f'block bootstrap ({self.block_seconds:g} s blocks = {self.block_frames()} '
                f'frames, {self.resamples} resamples)')

    def interval(self, values: ArrayLike) -> MeanCI:
        """Mean and 95% half-width of per-target values under this rule."""
        if self.times is None:
            return mean_ci(values)
        return block_bootstrap_ci(self._checked(values), self.block_frames(), self.resamples,
                                  self.seed)

    def ratio_interval(self, numerator: ArrayLike, denominator: ArrayLike) -> RatioCI:
        """Ratio of the means of two methods' per-target values on these targets, with a
        paired percentile bootstrap (in blocks over time for a recording)."""
        # one value per frame of a recording; paired_ratio_ci holds the numerator to the same
        return paired_ratio_ci(numerator, self._checked(denominator), self.block_frames(),
                               self.resamples, self.seed)

    def _checked(self, values: ArrayLike) -> NDArray[np.float64]:
        flat = _finite(values)
        if self.times is not None and flat.size != len(self.times):
            raise ValueError(f'{flat.size} values for {len(self.times)} frame times')
        return flat


def _finite(values: ArrayLike) -> NDArray[np.float64]:
    flat = np.asarray(values, dtype=np.float64).ravel()
    if flat.size == 0:
        raise ValueError('no values to average')
    if not np.isfinite(flat).all():
        raise ValueError('values contain NaN or inf')
    return flat


def block_bootstrap_ci(values: ArrayLike, block: int, resamples: int = BOOTSTRAP_RESAMPLES,
                       seed: int = 0) -> MeanCI:
    """Mean and 1.96 x the standard deviation of circular-block-bootstrap means.

    Each resample strings together ceil(n / block) blocks of `block` consecutive values (start
    drawn uniformly, wrapping round the end) and cuts it to n; neighbours stay neighbours, so
    a correlated series is not counted as n independent values.
    """
    flat = _finite(values)
    means = flat[_circular_blocks(flat.size, block, resamples, seed)].mean(axis=1)
    return MeanCI(float(flat.mean()), float(CI_Z * means.std(ddof=1)), flat.size,
                  BLOCK_BOOTSTRAP_CI)


def paired_ratio_ci(numerator: ArrayLike, denominator: ArrayLike, block: int = 1,
                    resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> RatioCI:
    """mean(numerator) / mean(denominator) and the 2.5 and 97.5 percentiles of that ratio over
    paired resamples: the same (circular, `block` long) stretches of targets for both."""
    num, den = _finite(numerator), _finite(denominator)
    if num.size != den.size:
        raise ValueError(f'{num.size} values against {den.size}: not the same targets')
    if den.mean() <= 0:
        raise ValueError('the denominator averages to zero or less: no ratio')
    index = _circular_blocks(num.size, block, resamples, seed)
    ratios = num[index].mean(axis=1) / np.maximum(den[index].mean(axis=1), 1e-12)
    low, high = np.percentile(ratios, [2.5, 97.5])
    return RatioCI(float(num.mean() / den.mean()), float(low), float(high), num.size,
                   PAIRED_BLOCK_BOOTSTRAP_CI if block > 1 else PAIRED_BOOTSTRAP_CI)


def _circular_blocks(n: int, block: int, resamples: int, seed: int) -> NDArray[np.int64]:
    """(resamples, n) indices: ceil(n / block) blocks of `block` consecutive indices each,
    starts drawn uniformly, wrapping round the end, cut to n."""
    if block < 1 or MIN_BLOCKS * block > n:
        raise IntervalError(f'{n} values hold fewer than {MIN_BLOCKS} blocks of {block}')
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n, size=(resamples, -(-n // block)))
    index: NDArray[np.int64] = (starts[:, :, None] + np.arange(block)).reshape(resamples, -1)[:, :n] % n
    return index


def mean_ci(values: ArrayLike) -> MeanCI:
    """Mean and 1.96 s / sqrt(n) with s the sample standard deviation (ddof=1)."""
    flat = _finite(values)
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
