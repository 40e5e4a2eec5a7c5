"""live.smoothing: rate limit, interpolation, the EMA, the paper's pipeline and the smoothers
defined in time."""

import math

import numpy as np
import pytest

from face_retarget.live.smoothing import (
    SMOOTHING_MODES,
    CommandSmoother,
    DriverSettings,
    ExponentialMovingAverage,
    TimeSmoother,
    interpolate,
    make_smoother,
    rate_limit,
)

TIME_MODES = [m for m in SMOOTHING_MODES if m != 'paper']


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


def _drive(settings: DriverSettings, input_rate: float, seconds: float = 2.0) -> np.ndarray:
    """The driver's setpoints at its control ticks for a step from 0 to 200 at t = 1 s, sent
    as a phone would: the current value, `input_rate` times a second."""
    smoother = make_smoother(settings, np.zeros(3), scale=np.full(3, 255.0))
    target = lambda t: np.where(t >= 1.0, [200.0, 50.0, 0.0], [0.0, 0.0, 0.0])  # noqa: E731
    sends = [k / input_rate for k in range(int(seconds * input_rate))]
    ticks = [0.0031 + j / settings.control_rate for j in range(int(seconds * settings.control_rate))]
    events = sorted([(t, 0) for t in sends] + [(t, 1) for t in ticks])
    out = []
    for t, kind in events:
        if kind == 0:
            smoother.push(target(t), t)
        else:
            out.append(smoother.tick(t).copy())
    return np.array(out)


@pytest.mark.parametrize('mode', TIME_MODES)
def test_time_smoothers_follow_the_same_face_at_5_20_and_60_hz_input(mode):
    settings = DriverSettings(smoothing=mode, control_rate=60.0, time_constant=0.04)
    at_60 = _drive(settings, 60.0)
    for rate in (5.0, 20.0):
        np.testing.assert_allclose(_drive(settings, rate), at_60, atol=1e-9)
    assert at_60[-1, 0] > 190 and at_60[50, 0] == 0.0   # it does move, and not before the step


def test_the_papers_pipeline_depends_on_the_input_rate():
    """Why the time smoothers exist: the same step sent at 5 and 60 Hz is followed differently
    (the queue is cleared by every message, the EMA runs once per message)."""
    settings = DriverSettings(smoothing='paper', control_rate=20.0)
    assert np.abs(_drive(settings, 5.0) - _drive(settings, 60.0)).max() > 20.0


@pytest.mark.parametrize('mode', ['first_order', 'critically_damped'])
def test_integration_is_exact_whatever_the_ticks(mode):
    """Late or uneven ticks change nothing: one tick at 0.3 s equals 300 ticks to it."""
    fine = TimeSmoother(np.zeros(1), mode, 0.05)
    coarse = TimeSmoother(np.zeros(1), mode, 0.05)
    for smoother in (fine, coarse):
        smoother.push(np.array([100.0]), 0.0)
    for k in range(1, 301):
        fine.tick(k / 1000)
    np.testing.assert_allclose(coarse.tick(0.3), fine.current, rtol=1e-9)


def test_step_responses_reach_90_percent_where_theory_says():
    tau = 0.05
    for mode, ninety in (('first_order', math.log(10) * tau), ('critically_damped', 3.8897 * tau)):
        smoother = TimeSmoother(np.zeros(1), mode, tau)
        smoother.push(np.array([1.0]), 0.0)
        times = np.arange(1, 2000) / 4000
        path = np.array([smoother.tick(t)[0] for t in times])
        assert np.all(np.diff(path) >= -1e-12) and path.max() <= 1.0 + 1e-9   # no overshoot
        assert abs(times[np.argmax(path >= 0.9)] - ninety) < 1e-3


def test_one_euro_smooths_a_still_face_harder_than_a_moving_one():
    """Small jitter around a still value is filtered strongly; a fast move gets a high cut-off
    and follows with less lag than the slowest cut-off alone would give."""
    rng = np.random.default_rng(0)
    euro = TimeSmoother(np.zeros(1), 'one_euro', 0.1, one_euro_beta=5.0, scale=np.ones(1))
    slow = TimeSmoother(np.zeros(1), 'first_order', 0.1)
    jitter_in, jitter_out = [], []
    for k in range(1, 121):
        t = k / 60
        x = np.array([0.5 + 0.01 * rng.standard_normal()])
        for smoother in (euro, slow):
            smoother.push(x, t)
        jitter_in.append(x[0])
        jitter_out.append(euro.tick(t)[0])
        slow.tick(t)
    assert np.std(np.diff(jitter_out[60:])) < 0.3 * np.std(np.diff(jitter_in[60:]))
    for k in range(121, 124):   # a fast move to 1.0: after 50 ms
        t = k / 60
        for smoother in (euro, slow):
            smoother.push(np.array([1.0]), t)
        euro.tick(t)
        slow.tick(t)
    assert euro.current[0] - 0.5 > 1.5 * (slow.current[0] - 0.5)


def test_lead_lets_a_lagging_actuator_follow_the_filtered_command():
    """An actuator with time constant tau_a driven by y + tau_a * y' follows y itself."""
    tau_a, dt = 0.03, 1 / 500
    errors = {}
    for lead in (0.0, tau_a):
        smoother = TimeSmoother(np.zeros(1), 'critically_damped', 0.03, lead=lead)
        smoother.push(np.array([1.0]), 0.0)
        z, worst = 0.0, 0.0
        y = TimeSmoother(np.zeros(1), 'critically_damped', 0.03)
        y.push(np.array([1.0]), 0.0)
        for k in range(1, 200):
            u = smoother.tick(k * dt)[0]
            z = u + (z - u) * math.exp(-dt / tau_a)   # the actuator, exactly, over one tick
            worst = max(worst, abs(z - y.tick(k * dt)[0]))
        errors[lead] = worst
    assert errors[tau_a] < 0.2 * errors[0.0]


def test_the_default_lead_extrapolates_a_moving_command_one_time_constant_ahead():
    """first_order with lead = 2 tau: on a ramp the setpoint runs tau ahead of the command
    (the filter's lag undone, then one tau of prediction); a held command is met exactly."""
    d = DriverSettings()
    assert d.smoothing == 'first_order' and d.lead == pytest.approx(2 * d.time_constant)
    smoother = make_smoother(d, np.zeros(1))
    slope = 100.0                                   # units per second
    for k in range(1, 1001):                        # commands at 1 kHz: a near-continuous ramp
        t = k / 1000
        smoother.push(np.array([slope * t]), t)
        out = smoother.tick(t)[0]
    assert out == pytest.approx(slope * (1.0 + d.time_constant), rel=2e-3)
    for k in range(1, 400):                         # held: the lead dies away with the rate
        out = smoother.tick(1.0 + k / 1000)[0]
    assert out == pytest.approx(slope, abs=1e-3)
    no_lead = make_smoother(DriverSettings(lead=0.0), np.zeros(1))
    for k in range(1, 1001):
        t = k / 1000
        no_lead.push(np.array([slope * t]), t)
        lagging = no_lead.tick(t)[0]
    assert lagging == pytest.approx(slope * (1.0 - d.time_constant), rel=2e-3)


def test_settings_are_checked_and_described():
    with pytest.raises(ValueError, match='smoothing'):
        DriverSettings(smoothing='kalman')
    with pytest.raises(ValueError, match='time_constant'):
        DriverSettings(time_constant=0.0)
    assert 'paper' in DriverSettings(smoothing='paper').describe()
    assert 'lead' not in DriverSettings(smoothing='paper').describe()   # paper mode has none
    text = DriverSettings(smoothing='one_euro', lead=0.015).describe()
    assert 'one_euro' in text and 'lead 15 ms' in text


@pytest.mark.parametrize('mode', TIME_MODES)
def test_hold_and_easing_restart_the_filter(mode):
    smoother = TimeSmoother(np.zeros(2), mode, 0.05, lead=0.02, scale=np.full(2, 255.0))
    smoother.push(np.array([100.0, 100.0]), 0.0)
    smoother.tick(0.05)
    smoother.hold(np.array([30.0, 7.0]))
    np.testing.assert_allclose(smoother.tick(0.06), [30, 7])   # exact, at rest there
    np.testing.assert_allclose(smoother.tick(1.0), [30, 7])
    for _ in range(3):
        smoother.ease_to_rest(15.0)
    assert smoother.at_rest
    smoother.push(np.array([10.0, 10.0]), 5.0)   # commands return after a long silence
    assert 0.0 < smoother.tick(5.01)[0] < 9.0   # smoothly, from rest


def test_the_shipped_params_file_gives_the_driver_its_defaults():
    """config/face_retarget_params.yaml is what `ros2 launch` loads: a value there that differs
    from DriverSettings would silently replace the measured default."""
    import dataclasses
    from pathlib import Path

    import yaml

    path = Path(__file__).resolve().parents[2] / 'config' / 'face_retarget_params.yaml'
    driver = yaml.safe_load(path.read_text())['/**/nikola_driver']['ros__parameters']
    defaults = dataclasses.asdict(DriverSettings())
    shared = sorted(set(driver) & set(defaults))
    assert len(shared) == len(defaults), f'not in the params file: {set(defaults) - set(driver)}'
    assert {k: driver[k] for k in shared} == {k: defaults[k] for k in shared}
