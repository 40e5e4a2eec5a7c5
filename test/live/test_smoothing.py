"""live.smoothing: rate limit, interpolation, the EMA and the driver's command smoother."""

import numpy as np
import pytest

from face_retarget.live.smoothing import (
    CommandSmoother,
    ExponentialMovingAverage,
    interpolate,
    rate_limit,
)


def test_rate_limit_and_interpolation():
    np.testing.assert_allclose(rate_limit([0, 100, 50], [30, 0, 52], 10), [10, 90, 52])
    steps = interpolate(np.array([0.0, 10.0]), np.array([8.0, 2.0]), 4)
    np.testing.assert_allclose(steps, [[2, 8], [4, 6], [6, 4], [8, 2]])
    with pytest.raises(ValueError, match='steps must be at least 1'):
        interpolate(np.zeros(2), np.ones(2), 0)


def test_ema():
    ema = ExponentialMovingAverage(0.5)
    np.testing.assert_allclose(ema.update([10.0]), [10.0])
    np.testing.assert_allclose(ema.update([20.0]), [15.0])
    with pytest.raises(ValueError, match='alpha'):
        ExponentialMovingAverage(0.0)


def test_command_smoother_paper_pipeline():
    smoother = CommandSmoother(rest=np.zeros(2), alpha=0.5, steps=4)
    np.testing.assert_allclose(smoother.tick(), [0, 0])      # at rest before any command
    smoother.push(np.array([80.0, 40.0]))                     # EMA from rest: (40, 20)
    ticks = np.stack([smoother.tick() for _ in range(5)])
    np.testing.assert_allclose(ticks, [[10, 5], [20, 10], [30, 15], [40, 20], [40, 20]])
    smoother.push(np.array([80.0, 40.0]))                     # EMA: (60, 30)
    smoother.tick()
    smoother.push(np.array([0.0, 0.0]))                       # newest wins: from (45, 22.5)
    np.testing.assert_allclose(smoother.tick(), [45 + (30 - 45) / 4, 22.5 + (15 - 22.5) / 4])
    smoother.hold(np.array([100.0, 7.0]))                     # exact, no smoothing
    np.testing.assert_allclose(smoother.tick(), [100, 7])
    for _ in range(3):
        smoother.ease_to_rest(40.0)
    np.testing.assert_allclose(smoother.current, [0, 0])
    assert smoother.at_rest
