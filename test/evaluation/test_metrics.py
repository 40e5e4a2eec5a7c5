"""BD, wBD and confidence intervals on hand-made cases."""

import numpy as np
import pytest

from face_retarget.evaluation.metrics import (
    SIGMA_FLOOR_FRACTION,
    blendshape_distance,
    mean_ci,
    wbd_weights,
    weighted_blendshape_distance,
)


def test_bd_is_the_sum_of_absolute_errors():
    observed = np.array([[0.5, 0.0, 1.0], [0.2, 0.2, 0.2]])
    targets = np.array([[0.0, 0.25, 1.0], [0.2, 0.0, 0.5]])
    np.testing.assert_allclose(blendshape_distance(observed, targets), [0.75, 0.5])


def test_bd_only_counts_the_selected_blendshapes():
    observed = np.array([[0.5, 0.9, 0.1]])
    targets = np.zeros((1, 3))
    np.testing.assert_allclose(blendshape_distance(observed, targets, np.array([0, 2])), [0.6])


def test_wbd_weights_are_mean_sigma_over_sigma():
    # column sigmas 0.5 and 0.25 (population std of [0, 1] and [0, 0.5]); mean 0.375
    train = np.array([[0.0, 0.0], [1.0, 0.5]])
    np.testing.assert_allclose(wbd_weights(train), [0.375 / 0.5, 0.375 / 0.25])
    observed = np.array([[0.1, 0.1]])
    targets = np.zeros((1, 2))
    w = wbd_weights(train)
    np.testing.assert_allclose(weighted_blendshape_distance(observed, targets, w),
                               [0.1 * 0.75 + 0.1 * 1.5])


def test_wbd_weights_floor_a_blendshape_that_never_moves():
    train = np.array([[0.0, 0.3, 0.0], [1.0, 0.3, 0.001], [0.5, 0.3, 0.0]])
    w = wbd_weights(train)
    assert w.max() == pytest.approx(1.0 / SIGMA_FLOOR_FRACTION)
    assert w[1] == pytest.approx(1.0 / SIGMA_FLOOR_FRACTION)   # constant column: the floor
    assert np.isfinite(w).all()


def test_wbd_equals_bd_when_all_blendshapes_spread_alike():
    rng = np.random.default_rng(0)
    train = np.tile(np.array([[0.0], [1.0]]), (1, 4))
    observed, targets = rng.random((5, 4)), rng.random((5, 4))
    np.testing.assert_allclose(
        weighted_blendshape_distance(observed, targets, wbd_weights(train)),
        blendshape_distance(observed, targets))


def test_mean_ci_is_1_96_s_over_sqrt_n():
    values = np.array([1.0, 2.0, 3.0, 4.0])
    result = mean_ci(values)
    assert result.mean == pytest.approx(2.5)
    assert result.ci == pytest.approx(1.96 * np.std(values, ddof=1) / 2.0)
    assert result.n == 4
    assert str(result) == '2.500 ± 1.265'
    assert mean_ci(np.array([7.0])).ci == 0.0


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match='differ in shape'):
        blendshape_distance(np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match='no values'):
        mean_ci(np.array([]))
    with pytest.raises(ValueError, match='NaN'):
        mean_ci(np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match='do not vary'):
        wbd_weights(np.ones((3, 2)))
    with pytest.raises(ValueError, match='2 weights for 3'):
        weighted_blendshape_distance(np.zeros((1, 3)), np.zeros((1, 3)), np.ones(2))
