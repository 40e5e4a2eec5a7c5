"""Settle detection: noise at rest, dead time, time scale, the stillness test."""

from __future__ import annotations

import numpy as np
import pytest

from face_retarget.data.settle import (
    SettleDetector,
    camera_noise,
    decay_time_constant,
    onset_time,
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
