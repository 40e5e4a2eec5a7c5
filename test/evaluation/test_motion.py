"""evaluation.motion: motion to mimic, tracking lag and jitter find what was put in."""

import math

import numpy as np
import pytest

from face_retarget.evaluation.motion import (
    held_values,
    jitter,
    motion_to_mimic,
    percentiles,
    score_stream,
    tracking,
)


def _lagging_face(times, sent_times, sent, delay, tau):
    """A face that shows the phone's frames `delay` s late through a first-order lag `tau`."""
    shown = np.zeros((times.size, sent.shape[1]))
    y = sent[0].copy()
    for k, t in enumerate(times):
        if k:
            dt = t - times[k - 1]
            x = held_values(sent_times, sent, [t - delay])[0]
            y = x + (y - x) * math.exp(-dt / tau)
        shown[k] = y
    return shown


def test_motion_to_mimic_finds_an_injected_lag():
    """A step seen through 80 ms of dead time and a 20 ms lag covers 90% of its way at
    80 + 2.3 * 20 ms; the camera's 1 kHz frames bound the error."""
    before, after = np.zeros(52), np.zeros(52)
    after[[3, 17, 25]] = [0.8, 0.5, 0.3]
    sent_times = np.array([0.0, 1.0])
    times = np.arange(0, 2.0, 0.001)
    face = _lagging_face(times, sent_times, np.stack([before, after]), 0.08, 0.02)
    got = motion_to_mimic(times, face, 1.0, before, after)
    assert got == pytest.approx(0.08 + math.log(10) * 0.02, abs=0.002)
    assert motion_to_mimic(times[:1080], face[:1080], 1.0, before, after) is None  # too soon
    with pytest.raises(ValueError, match='same'):
        motion_to_mimic(times, face, 1.0, before, before)


def test_tracking_finds_the_lag_that_was_put_in_and_scores_now_worse():
    rng = np.random.default_rng(0)
    sent_times = np.arange(0, 6, 1 / 60)
    walk = np.cumsum(rng.normal(0, 0.02, (sent_times.size, 52)), axis=0)
    sent = np.clip(0.4 + walk, 0, 1)
    frames_at = np.arange(0.003, 6, 1 / 60)
    face = held_values(sent_times, sent, frames_at - 0.1)   # a pure 100 ms delay
    result = tracking(sent_times, sent, frames_at, face)
    assert result.best_lag == pytest.approx(0.1, abs=1 / 60)
    assert result.bd_best_lag < 0.2 * result.bd_now
    assert result.to_json()['best_lag_ms'] == pytest.approx(1000 * result.best_lag)
    # the frames behind the mean, for an interval over time
    assert result.frame_times.shape == result.bd_now_per_frame.shape == (result.frames,)
    assert result.bd_now_per_frame.mean() == pytest.approx(result.bd_now)
    assert result.frame_times[0] >= 0.3 and 'bd_now_per_frame' not in result.to_json()


def test_jitter_and_percentiles():
    assert jitter(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 4.0]])) == pytest.approx(1.5)
    with pytest.raises(ValueError, match='two ticks'):
        jitter(np.zeros((1, 3)))
    stats = percentiles([0.1, 0.2, None, 0.3])
    assert stats['p50_ms'] == pytest.approx(200.0) and stats['missed'] == 1 and stats['n'] == 3


def test_frames_are_scored_at_capture_and_as_delivered():
    # a face that shows exactly what the phone sent, the moment it is captured; its camera
    # (another phase, 60 Hz) delivers each frame 1/60 s later
    rng = np.random.default_rng(3)
    sent_at = 10.0 + np.arange(0.0, 8.0, 1 / 60)
    slow = np.cumsum(rng.normal(0.0, 0.02, (sent_at.size, 52)), axis=0)
    sent = np.clip(0.5 + slow - slow.mean(axis=0), 0.0, 1.0)
    captured = 10.003 + np.arange(0.0, 8.0, 1 / 60)
    latency = 1 / 60
    camera = (captured + latency, held_values(sent_at, sent, captured))
    neutral, default, idx = np.zeros(52), np.zeros(52), np.arange(52)
    static = np.ones(sent_at.size)
    at_face, _ = score_stream(camera, (sent_at, sent), neutral, default, idx, static, latency)
    delivered, held = score_stream(camera, (sent_at, sent), neutral, default, idx, static, 0.0)
    assert at_face.bd_now == pytest.approx(0.0, abs=1e-12) and at_face.best_lag == 0.0
    # as delivered, the camera's latency looks like a lag of the face (the first trial lag
    # that brings the frame back within the send it showed, 3 ms after that send)
    assert delivered.bd_now > 0.1 and 0.0 < delivered.best_lag <= latency
    assert delivered.bd_best_lag == pytest.approx(0.0, abs=1e-12)
    # the frames scored are stamped at capture in the first, at arrival in the second
    assert np.all(np.isin(np.round(at_face.frame_times, 9), np.round(captured, 9)))
    assert np.all(np.isin(np.round(delivered.frame_times, 9), np.round(captured + latency, 9)))
    assert held.shape == (delivered.frames,)
