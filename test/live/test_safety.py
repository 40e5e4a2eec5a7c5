"""Skin safety as an invariant (hypothesis): for random and adversarial input, on Nikola and on
random robot descriptions, whatever `core.safety` lets out is inside every range and never has
both sides of an antagonistic pair active; bad input raises and leaves nothing to send. Covers
the safety filter (with and without its rate limit) and the driver's EMA + interpolation +
easing-to-rest path, every intermediate setpoint included, and the integers on the wire."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from face_retarget.face.robot import load_robot, robot_from_dict
from face_retarget.live.safety import (
    NOT_FINITE,
    NOT_NUMERIC,
    WRONG_SIZE,
    SafeSetpoints,
    SkinSafetyFilter,
    UnsafeInputError,
)
from face_retarget.live.smoothing import SMOOTHING_MODES, DriverSettings

NIKOLA = load_robot()
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Adversarial finite numbers: huge, tiny, negative, just around the ranges' edges.
EDGY = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, -0.0, 0.4999, 0.5, 1.0, 254.5, 255.0, 255.5, 256.0, -1.0, 1e308,
                     -1e308, 5e-324]),
    st.integers(-10**6, 10**6).map(float),
)
BAD_VALUE = st.sampled_from([np.nan, np.inf, -np.inf])


@st.composite
def robots(draw):
    """A random robot description: 1..12 actuators, integer ranges, overlapping pairs."""
    n = draw(st.integers(1, 12))
    actuators = []
    for k in range(n):
        lo = draw(st.integers(-300, 300))
        hi = lo + draw(st.integers(1, 600))
        rest = draw(st.integers(lo, hi))
        actuators.append({'name': f'a{k}', 'min': lo, 'max': hi, 'rest': rest})
    pairs = []
    if n >= 2:
        # Pairs may share members (an actuator opposing several others) and chain.
        for _ in range(draw(st.integers(0, 2 * n))):
            i, j = draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=2, unique=True))
            pairs.append([f'a{i}', f'a{j}'])
    return robot_from_dict({'name': 'random', 'actuators': actuators, 'antagonistic_pairs': pairs})


def any_robot():
    return st.one_of(st.just(NIKOLA), robots())


def commands_for(robot, elements=EDGY):
    return st.lists(elements, min_size=robot.num_actuators, max_size=robot.num_actuators)


def assert_safe(robot, out):
    out = np.atleast_2d(out)
    assert np.isfinite(out).all()
    assert (out >= robot.lower).all() and (out <= robot.upper).all(), out
    for i, j in robot.antagonistic_pairs:
        assert not ((out[:, i] > robot.lower[i]) & (out[:, j] > robot.lower[j])).any(), (i, j, out)


@SETTINGS
@given(data=st.data(), robot=any_robot())
def test_filter_output_is_always_safe(data, robot):
    safety = SkinSafetyFilter(robot)
    raw = data.draw(commands_for(robot))
    out = safety.filter(raw)
    assert out.shape == (robot.num_actuators,)
    assert_safe(robot, out)
    assert_safe(robot, np.array(safety.to_wire(out)))
    # A command that is already safe passes unchanged: the filter corrects, it does not distort.
    assert np.array_equal(safety.filter(out), out)


@SETTINGS
@given(data=st.data(), robot=any_robot(), max_step=st.floats(0.5, 500))
def test_rate_limited_filter_stays_safe_and_steps_at_most_max_step(data, robot, max_step):
    safety = SkinSafetyFilter(robot, max_step=max_step)
    previous = None
    for raw in data.draw(st.lists(commands_for(robot), min_size=2, max_size=6)):
        out = safety.filter(raw)
        assert_safe(robot, out)
        if previous is not None:
            # make_safe after the step rounds (0.5) and the skin rule may pull an actuator
            # down to its min, never further or upward.
            step = out - previous
            assert (step <= max_step + 0.5).all()
            assert (step >= np.minimum(-max_step - 0.5, robot.lower - previous)).all()
        previous = out


@SETTINGS
@given(data=st.data(), robot=any_robot())
def test_bad_input_is_refused_and_changes_nothing(data, robot):
    safety = SkinSafetyFilter(robot, max_step=10.0)
    first = safety.filter(robot.rest)
    kind = data.draw(st.sampled_from(['non_finite', 'short', 'long', 'nested', 'strings', 'bool',
                                      'complex', 'object', 'scalar', 'ragged']))
    n = robot.num_actuators
    if kind == 'non_finite':
        raw = data.draw(commands_for(robot))
        raw[data.draw(st.integers(0, n - 1))] = data.draw(BAD_VALUE)
        reason = NOT_FINITE
    elif kind == 'short':
        raw, reason = data.draw(st.lists(EDGY, max_size=n - 1)), WRONG_SIZE
    elif kind == 'long':
        raw, reason = data.draw(st.lists(EDGY, min_size=n + 1, max_size=n + 40)), WRONG_SIZE
    elif kind == 'nested':
        raw, reason = np.zeros((2, n)), WRONG_SIZE
    elif kind == 'strings':
        raw, reason = ['1.0'] * n, NOT_NUMERIC
    elif kind == 'bool':
        raw, reason = [True] * n, NOT_NUMERIC
    elif kind == 'complex':
        raw, reason = np.ones(n, dtype=complex), NOT_NUMERIC
    elif kind == 'object':
        raw, reason = [object()] * n, NOT_NUMERIC
    elif kind == 'scalar':
        raw, reason = 5.0, WRONG_SIZE
    else:
        raw, reason = [[1.0], [1.0, 2.0]] + [0.0] * (n - 2), NOT_NUMERIC
    with pytest.raises(UnsafeInputError) as err:
        safety.filter(raw)
    assert err.value.reason == reason and str(err.value)
    assert np.array_equal(safety.last, first), 'a refused input must not move the rate limiter'


@SETTINGS
@given(data=st.data(), robot=any_robot(), alpha=st.floats(0.01, 1.0),
       steps=st.integers(1, 8), rest_step=st.floats(0.5, 300),
       mode=st.sampled_from(SMOOTHING_MODES), tau=st.floats(0.005, 0.5),
       lead=st.sampled_from([0.0, 0.015, 0.2]))
def test_driver_pipeline_every_setpoint_is_safe(data, robot, alpha, steps, rest_step, mode, tau,
                                                lead):
    """Pushes (every smoothing mode, with a lead that overshoots), exact holds, bad input and
    watchdog easing, interleaved: every tick's setpoint, intermediate ones included, is safe
    and survives the wire check."""
    driver = DriverSettings(smoothing=mode, ema_alpha=alpha, interpolation_steps=steps,
                              time_constant=tau, lead=lead)
    setpoints = SafeSetpoints(robot, driver)
    clock = iter(np.arange(1, 10000) / 50.0)
    wire = SkinSafetyFilter(robot)
    actions = data.draw(st.lists(st.sampled_from(['push', 'hold', 'bad', 'tick', 'rest']),
                                 min_size=3, max_size=25))
    for action in actions:
        if action == 'push':
            setpoints.push(data.draw(commands_for(robot)), next(clock))
        elif action == 'hold':
            setpoints.hold(data.draw(commands_for(robot)))
        elif action == 'bad':
            before = setpoints.smoother.current.copy()
            with pytest.raises(UnsafeInputError):
                setpoints.push([np.nan] * robot.num_actuators, next(clock))
            assert np.array_equal(setpoints.smoother.current, before)
        for _ in range(steps + 1):
            out = (setpoints.ease_to_rest(rest_step) if action == 'rest'
                   else setpoints.tick(next(clock)))
            assert_safe(robot, out)
            assert_safe(robot, np.array(wire.to_wire(out)))


def test_interpolating_between_safe_commands_would_tear_without_the_final_check():
    """The case the per-tick check exists for: the midpoint of two safe commands on either
    side of a pair has both sides active; the pipeline never emits it."""
    i, j = NIKOLA.antagonistic_pairs[0]
    a, b = NIKOLA.rest.copy(), NIKOLA.rest.copy()
    a[i], b[j] = 200, 200
    assert NIKOLA.violations((a + b) / 2).any()
    setpoints = SafeSetpoints(NIKOLA, DriverSettings(smoothing='paper', ema_alpha=1.0))
    setpoints.hold(a)
    setpoints.tick(0.0)
    setpoints.push(b, 0.01)
    ticks = np.stack([setpoints.tick(0.05 * k) for k in range(1, 5)])
    assert not NIKOLA.violations(ticks).any()
    assert np.array_equal(ticks[-1], NIKOLA.make_safe(b))


def test_non_integer_ranges_cannot_go_on_the_wire():
    robot = robot_from_dict({'name': 'half', 'actuators': [{'name': 'a', 'min': 0.5, 'max': 9.5}]})
    safety = SkinSafetyFilter(robot)
    from face_retarget.live.safety import UnsafeCommandError, integer_ranges

    assert not integer_ranges(robot) and integer_ranges(NIKOLA)
    with pytest.raises(UnsafeCommandError):
        safety.to_wire(np.array([0.5]))  # rounds to 0, below min: refused, not sent
