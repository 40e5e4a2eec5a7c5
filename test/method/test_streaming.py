"""method.streaming: the warm start and the stream solver the optimiser node runs."""

import numpy as np
import pytest

from face_retarget.face.arkit import calibrate
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.amortized import AMORTIZED_KEY
from face_retarget.method.model import load_model
from face_retarget.method.solver import load_retargeter
from face_retarget.method.solver.objective import surrogate_distance
from face_retarget.method.streaming import StreamSolver, WarmStart, live_method


def test_warm_start_from_the_last_solution_only_when_the_target_is_close():
    warm = WarmStart(steps=200, warm_steps=50, threshold=0.05)
    a = np.full(52, 0.2)
    assert warm.plan(a) == (None, 200)  # nothing solved yet
    solution = np.linspace(-1, 1, 32)
    warm.remember(a, solution)
    start, steps = warm.plan(a + 0.01)
    np.testing.assert_array_equal(start, solution)
    assert steps == 50
    assert warm.plan(a + 0.2) == (None, 200)  # moved too far: a distant start only slows it
    warm.threshold = 0.0  # settings change at run time: never warm now
    warm.steps = 20
    assert warm.plan(a) == (None, 20)


def _stream_targets(robot, retargeter, n=12):
    """A face moving smoothly between two reachable expressions, as a take would."""
    face = make_virtual_face(robot, seed=3)
    rng = np.random.default_rng(4)
    a, b = (robot.make_safe(robot.lower + rng.uniform(0, 1, robot.num_actuators)
                            * (robot.upper - robot.lower)) for _ in range(2))
    path = np.array([robot.make_safe(a + f * (b - a)) for f in np.linspace(0, 1, n)])
    return calibrate(face.observe(path), retargeter.robot_default)


def test_best_keeps_the_better_of_warm_and_default_start(trained_model, robot):
    retargeter = load_retargeter(trained_model, robot=robot)
    targets = _stream_targets(robot, retargeter)
    mask = robot.blendshape_mask
    best = StreamSolver(retargeter, mode='best', steps=60, warm_steps=15, threshold=1.0)
    paper = StreamSolver(retargeter, mode='paper', steps=60, warm_steps=15, threshold=1.0)
    for target in targets:
        x_best, x_paper = best.solve_normalised(target), paper.solve_normalised(target)
        fresh = retargeter.solve_normalised(target[None, :], steps=60)
        d = surrogate_distance(retargeter.surrogate, np.stack([x_best, x_paper, fresh[0]]),
                               np.repeat(target[None, :], 3, axis=0), mask)
        # never worse than the offline solve of this frame; the paper's warm start may be
        assert d[0] <= d[2] + 1e-6
        paper.warm.remember(target, x_paper)
    assert best.solved == len(targets) and 0 <= best.warm_kept <= len(targets) - 1
    commands = best.solve(targets[-1])
    assert commands.dtype == np.int64 and not robot.violations(commands[None, :]).any()


def test_off_solves_every_frame_from_the_default_start(trained_model, robot):
    retargeter = load_retargeter(trained_model, robot=robot)
    target = _stream_targets(robot, retargeter, n=2)[1]
    off = StreamSolver(retargeter, mode='off', steps=40)
    first = off.solve_normalised(target)
    np.testing.assert_allclose(off.solve_normalised(target), first)   # no memory of the last
    assert off.warm_kept == 0
    np.testing.assert_allclose(first, retargeter.solve_normalised(target[None, :], steps=40)[0])
    with pytest.raises(ValueError, match='warm start mode'):
        StreamSolver(retargeter, mode='sometimes')


def test_live_method_auto_takes_the_network_only_where_there_is_one(trained_model, robot):
    bundle = load_model(trained_model, robot=robot)   # a surrogate alone
    assert live_method('auto', bundle) == 'adam'
    assert live_method('adam', bundle) == 'adam'
    with pytest.raises(ValueError, match='no amortized network'):
        live_method('amortized_refine', bundle)
    with pytest.raises(ValueError, match="'guess' is not one of"):
        live_method('guess', bundle)
    bundle.metadata[AMORTIZED_KEY] = {}     # marks what train-amortized adds to a model file
    bundle.extra_state[AMORTIZED_KEY] = {}
    assert live_method('auto', bundle) == 'amortized_refine'
    assert live_method('amortized', bundle) == 'amortized'
