"""BD, wBD and confidence intervals on hand-made cases."""

import numpy as np
import pytest

from face_retarget.evaluation.metrics import (
    BLOCK_BOOTSTRAP_CI,
    NORMAL_CI,
    PAIRED_BLOCK_BOOTSTRAP_CI,
    PAIRED_BOOTSTRAP_CI,
    SIGMA_FLOOR_FRACTION,
    IntervalError,
    IntervalRule,
    blendshape_distance,
    block_bootstrap_ci,
    mean_ci,
    paired_ratio_ci,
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


def _ar1(n: int, rho: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = np.zeros(n)
    for k in range(1, n):
        out[k] = rho * out[k - 1] + rng.normal()
    return out


def test_block_bootstrap_matches_the_plain_interval_on_independent_values():
    values = np.random.default_rng(1).normal(size=600)
    plain, boot = mean_ci(values), block_bootstrap_ci(values, block=10, seed=0)
    assert boot.mean == plain.mean and boot.n == 600 and boot.method == BLOCK_BOOTSTRAP_CI
    assert boot.ci == pytest.approx(plain.ci, rel=0.25)
    assert block_bootstrap_ci(values, block=10, seed=0) == boot        # seeded: reproducible


def test_block_bootstrap_widens_the_interval_of_a_correlated_series():
    # neighbouring frames nearly the same (rho 0.97): far fewer than n independent values
    values = _ar1(600, 0.97, seed=2)
    plain, boot = mean_ci(values), block_bootstrap_ci(values, block=60, seed=0)
    assert boot.ci > 3 * plain.ci


def test_interval_rule_of_a_recording_and_its_refusals():
    times = np.arange(300) * 0.4                   # 120 s of frames every 0.4 s
    rule = IntervalRule.recording(times, block_seconds=5.0)
    assert rule.method == BLOCK_BOOTSTRAP_CI and rule.block_frames() == 13
    assert '300 frames over 120 s' in rule.describe(300) and '5 s blocks = 13 frames' in rule.describe(300)
    assert rule.interval(np.ones(300)).ci == 0.0
    with pytest.raises(ValueError, match='200 values for 300 frame times'):
        rule.interval(np.ones(200))
    assert IntervalRule().method == NORMAL_CI and 'independent' in IntervalRule().describe(5)
    with pytest.raises(IntervalError, match=r'spans 9\.0 s .* shorter than 2 bootstrap blocks of 5 s'):
        IntervalRule.recording(np.arange(10.0), what='take')
    with pytest.raises(ValueError, match='at least 1 s'):
        IntervalRule.recording(times, block_seconds=0.5)
    with pytest.raises(IntervalError, match='must increase'):
        IntervalRule.recording(np.zeros(5))


def test_a_paired_ratio_sees_through_what_both_methods_share():
    # Two methods on the same 300 targets: the targets' own difficulty varies a lot (shared),
    # the second method is 3% worse with a little noise of its own. Unpaired intervals overlap
    # completely; the paired interval of the ratio is narrow and excludes 1.
    rng = np.random.default_rng(3)
    shared = rng.gamma(2.0, 0.5, size=300)
    a = shared * 1.03 + rng.normal(0, 0.01, size=300)
    ratio = paired_ratio_ci(a, shared, seed=0)
    assert ratio.ratio == pytest.approx(a.mean() / shared.mean())
    assert 1.0 < ratio.low < 1.03 < ratio.high < 1.06 and ratio.method == PAIRED_BOOTSTRAP_CI
    assert mean_ci(a).ci > 10 * (ratio.high - ratio.low) / 2 * shared.mean()
    assert 'whole interval is above 1' in ratio.verdict(1.0)
    assert 'whole interval is at or below 1.1' in ratio.verdict(1.1)
    assert 'cannot tell' in ratio.verdict(1.03)
    assert str(ratio).startswith(f'{ratio.ratio:.3f} [')
    assert paired_ratio_ci(a, shared, seed=0) == ratio              # seeded: reproducible
    assert type(ratio).from_json(ratio.to_json()) == ratio            # reports read it back


def test_a_recordings_ratio_interval_is_resampled_in_blocks():
    # a slow drift shared by nothing: correlated frames make the ratio less certain than n
    # independent values would say
    times = np.arange(600) / 10.0
    den = np.ones(600)
    num = 1.0 + 0.2 * _ar1(600, 0.98, seed=4)
    rule = IntervalRule.recording(times, block_seconds=5.0)
    blocked, plain = rule.ratio_interval(num, den), IntervalRule().ratio_interval(num, den)
    assert blocked.method == PAIRED_BLOCK_BOOTSTRAP_CI and blocked.n == 600
    assert blocked.ratio == plain.ratio
    assert blocked.high - blocked.low > 3 * (plain.high - plain.low)
    with pytest.raises(ValueError, match='599 values against 600'):
        rule.ratio_interval(num[:-1], den)
    with pytest.raises(ValueError, match='not the same targets'):
        paired_ratio_ci(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match='zero or less'):
        paired_ratio_ci(np.ones(4), np.zeros(4))
    with pytest.raises(IntervalError, match='fewer than 2 blocks'):
        paired_ratio_ci(np.ones(4), np.ones(4), block=3)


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
