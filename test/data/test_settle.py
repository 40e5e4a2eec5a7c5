"""Settle detection: noise at rest, dead time, time scale, the stillness test."""

from __future__ import annotations

import numpy as np
import pytest

from face_retarget.data.settle import (
    PREDICT_MAX_SE,
    SettleDetector,
    camera_noise,
    decay_time_constant,
    onset_time,
    prediction_frames,
    tail_noise,
    tail_prediction,
    window_for,
)


def test_camera_noise_is_the_spread_at_rest_floored():
    rng = np.random.default_rng(0)
    frames = 0.3 + rng.normal(0, 0.01, (200, 52))
    frames[:, 3] = 0.3                                   # a shape with no noise at all
    frames[:, 5] = np.clip(rng.normal(0, 0.01, 200), 0, 1)   # clipped at 0 half the time
    sigma = camera_noise(frames)
    assert np.median(sigma) == pytest.approx(0.01, rel=0.15)
    assert sigma[3] == pytest.approx(0.2 * np.median(sigma))   # the floor
    # clipped at rest: its spread there (about 0.58 of the noise) would be too small
    assert frames[:, 5].std() < 0.7 * 0.01 and sigma[5] == pytest.approx(np.median(sigma))
    with pytest.raises(ValueError, match='at least 3 frames'):
        camera_noise(frames[:2])


def test_onset_is_the_first_frame_that_left_the_previous_pose():
    sigma = np.full(52, 0.01)
    times = np.arange(1, 11) / 60
    frames = np.zeros((10, 52))
    frames[4:, 7] = 0.2                                   # moved from the 5th frame on
    assert onset_time(times, frames, np.zeros(52), sigma, 0.0) == pytest.approx(5 / 60)
    assert onset_time(times, np.zeros((10, 52)), np.zeros(52), sigma, 0.0) is None


def test_decay_time_constant_recovers_a_known_tail():
    rng = np.random.default_rng(1)
    times = np.arange(1, 61) / 60
    tau = 0.05
    frames = 0.4 - 0.3 * np.exp(-times / tau)[:, None] * np.ones(52)
    frames = frames + rng.normal(0, 0.002, frames.shape)
    est = decay_time_constant(times, frames, np.full(52, 0.002), frames[-10:].mean(axis=0))
    assert est == pytest.approx(tau, rel=0.15)


def test_a_slower_face_gets_a_longer_window():
    windows = [window_for(tau, 1 / 60) for tau in (0.0, 0.01, 0.03, 0.1, 0.3)]
    assert windows == sorted(windows) and windows[0] == 4 and windows[-1] > 12
    assert all(w % 2 == 0 for w in windows)


def test_still_frames_pass_a_crawl_does_not():
    rng = np.random.default_rng(2)
    sigma = np.full(52, 0.01)
    still = SettleDetector(sigma, window=4, dead_time=0.03, cap=1.0)
    still.start(0.0)
    results = [still.feed(k / 60, 0.5 + rng.normal(0, 0.01, 52)) for k in range(1, 20)]
    assert not any(results[:1])                           # inside the dead time: not judged
    assert any(results)
    # A turning point of ringing (8 Hz, an overshooting valve) looks still to one window, not
    # to two in a row.
    times = np.arange(1, 40) / 60
    wave = 0.5 + 0.2 * np.cos(2 * np.pi * 8.0 * times)
    judged = {}
    for confirm in (1, 2):
        ringing = SettleDetector(sigma, window=4, cap=1.0, confirm=confirm)
        ringing.start(0.0)
        judged[confirm] = [ringing.feed(t, np.full(52, v)) for t, v in zip(times, wave)]
    assert any(judged[1]) and not any(judged[2])
    crawl = SettleDetector(sigma, window=4, cap=0.5)
    crawl.start(0.0)
    fed = [crawl.feed(k / 60, np.full(52, 0.2 + 0.02 * k)) for k in range(1, 40)]
    assert fed.index(True) == 29 and crawl.capped       # only the cap stopped it


def _approach(times, tau, start, end, sigma, rng):
    """A first-order approach from `start` to `end` (B,), sampled at `times`, with noise."""
    clean = end + (start - end) * np.exp(-times / tau)[:, None]
    return clean + rng.normal(0, sigma, clean.shape)


def test_the_tail_fit_extrapolates_a_first_order_approach_and_refuses_a_ramp():
    rng = np.random.default_rng(3)
    tau, sigma = 0.03, np.full(52, 0.01)
    end, start = np.full(52, 0.9), np.full(52, 0.1)
    times = np.arange(1, 6) / 60                          # the first five frames: moving
    frames = _approach(times, tau, start, end, 0.01, rng)
    asymptote, left, chi2 = tail_prediction(times, frames, sigma, tau)
    # the last frame is 5 sigma from rest; the extrapolation only the noise of the fit
    assert np.mean(end - frames[-1]) > 0.045
    assert np.abs(asymptote - end).max() < 4.5 * tail_noise(5, 1 / 60, tau) * 0.01
    assert np.median(left) > 3 and chi2.max() < 8
    # a ramp: steady motion does not look like a decay (it fits badly, or leaves too much)
    ramp = 0.3 + 0.1 * np.arange(5)[:, None] * np.ones(52)
    _, left, chi2 = tail_prediction(times, ramp, sigma, tau)
    assert chi2.min() > 8 or left.min() > 6
    with pytest.raises(ValueError, match='at least 3 frames'):
        tail_prediction(times[:2], frames[:2], sigma, tau)
    with pytest.raises(ValueError, match='tau must be positive'):
        tail_prediction(times, frames, sigma, 0.0)


def test_the_tail_fit_window_is_as_long_as_its_noise_needs():
    frames = [prediction_frames(tau, 1 / 60) for tau in (0.01, 0.03, 0.05, 0.1)]
    assert frames == sorted(frames) and frames[0] == 4
    assert prediction_frames(0.0, 1 / 60) == 0 and prediction_frames(2.0, 1 / 60) == 0
    for tau, k in zip((0.01, 0.03, 0.05, 0.1), frames):
        assert tail_noise(k, 1 / 60, tau) <= PREDICT_MAX_SE
    # tail_noise is the spread of the extrapolated reading of pure noise, in sigma
    rng = np.random.default_rng(4)
    times = np.arange(6) / 60
    noise = rng.normal(0, 0.01, (4000, 6, 1))
    spread = np.std([tail_prediction(times, n, np.full(1, 0.01), 0.05)[0][0] for n in noise])
    assert spread / 0.01 == pytest.approx(tail_noise(6, 1 / 60, 0.05), rel=0.05)


def test_prediction_records_an_approach_before_rest_and_never_a_ramp():
    rng = np.random.default_rng(5)
    tau, sigma = 0.03, np.full(52, 0.01)
    times = np.arange(1, 60) / 60
    k = prediction_frames(tau, 1 / 60)
    stops, behind, bias = {0: [], k: []}, [], []
    for _ in range(60):
        end, start = rng.uniform(0.2, 0.8, 52), rng.uniform(0.2, 0.8, 52)
        clean = end + (start - end) * np.exp(-(times - 0.02) / tau)[:, None]
        clean[times < 0.02] = start                       # the dead time: nothing moves yet
        frames = clean + rng.normal(0, 0.01, clean.shape)
        toward = np.sign(end - start)
        for frames_of_fit in (0, k):
            detector = SettleDetector(sigma, window=4, dead_time=0.02, cap=1.0)
            detector.predict(tau, frames_of_fit)
            detector.start(0.0, start)
            stop = next(i for i, (t, f) in enumerate(zip(times, frames)) if detector.feed(t, f))
            stops[frames_of_fit].append(times[stop])
            assert detector.predicted == bool(frames_of_fit)
            if frames_of_fit:
                # the face itself is still on its way; the reading is where it will be
                behind.append(((clean[stop] - end) * toward).mean() / 0.01)
                bias.append(((detector.reading() - end) * toward).mean() / 0.01)
                assert np.abs(detector.reading() - end).max() < 0.05
    assert np.mean(stops[k]) < np.mean(stops[0]) - 1 / 60      # sooner than stillness
    assert np.mean(behind) < -0.3 and abs(np.mean(bias)) < 0.15
    # a steady ramp (15 sigma a frame: a rate-limited part) is read at the cap, never
    # extrapolated (a slow one can pass for a tail: data.settle says so)
    ramp = SettleDetector(sigma / 10, window=4, cap=0.5)
    ramp.predict(tau, k)
    ramp.start(0.0)
    fed = [ramp.feed(t, np.full(52, 0.015 * k)) for k, t in enumerate(times)]
    assert fed.index(True) == 29 and ramp.capped and not ramp.predicted
    with pytest.raises(ValueError, match='prediction needs'):
        SettleDetector(sigma).predict(0.0, 5)
