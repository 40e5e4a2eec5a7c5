"""The live face's tracking goal figure, on series made up here (no graph)."""

import numpy as np
import pytest

from face_retarget.benchmarks.live_face import goal_tracking
from face_retarget.evaluation.metrics import IntervalError
from face_retarget.evaluation.motion import Tracking


def _track(times: np.ndarray, bd: np.ndarray) -> Tracking:
    return Tracking(float(bd.mean()), float(bd.mean()), 0.0, times.size, times, bd)


def test_goal_tracking_gives_each_stretch_and_a_paired_interval_over_time():
    times = np.arange(0.0, 36.0, 1 / 60)
    static = 1.0 + 0.5 * np.sin(times)          # hard and easy moments, shared by both
    bd = static * np.where(times < 12, 1.1, np.where(times < 24, 1.3, 1.2))
    goal = goal_tracking(_track(times, bd), static, 12.0)
    assert goal['stretch_ratios'] == pytest.approx([1.1, 1.3, 1.2], abs=1e-9)
    ci = goal['ratio_interval']
    assert goal['ratio_now'] == pytest.approx(bd.mean() / static.mean())
    assert ci['low'] < goal['ratio_now'] < ci['high']
    # the interval reflects the stretches' spread, not the shared hard and easy moments
    assert ci['low'] > 1.1 and ci['high'] < 1.3
    assert goal['block_seconds'] == 5.0 and goal['seconds'] == pytest.approx(36.0, abs=0.02)


def test_a_short_last_stretch_is_not_one_and_a_short_stream_has_no_interval():
    times = np.arange(0.0, 15.0, 1 / 60)          # 12 s and a 3 s tail
    ones = np.ones_like(times)
    assert len(goal_tracking(_track(times, ones), ones, 12.0)['stretch_ratios']) == 1
    short = np.arange(0.0, 4.0, 1 / 60)
    with pytest.raises(IntervalError, match='tracked stream'):
        goal_tracking(_track(short, np.ones_like(short)), np.ones_like(short), 12.0)

