"""Closed-loop evaluation (paper, IV-B..E): methods, targets, BD / wBD tables, solver studies.

A *method* is a callable ``targets (N, 52) calibrated -> commands (N, C)``. Methods are built
from an EvaluationContext by factories kept in a registry, so adding one is one call::

    register_method('amortized', lambda ctx: AmortizedSolver(ctx.bundle).solve)

Every method's commands are applied to the face backend (`observe_checked`), the reading is
calibrated with the model file's robot default and compared with the target over the robot's
blendshapes. `oracle` (robot faces only) re-applies the test set's own ground-truth commands.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from face_retarget.core.amortized import AMORTIZED_METHODS
from face_retarget.core.backend import FaceBackend, observe_checked
from face_retarget.core.baselines import (
    InverseNetworkBaseline,
    LinearRegressionBaseline,
    NearestNeighbourBaseline,
    RandomBaseline,
    inverse_network_from_state,
)
from face_retarget.core.calibration import calibrate, calibration_frame_indices, neutral_from_frames
from face_retarget.core.dataset import CollectionData, split_indices
from face_retarget.core.livelink import Recording
from face_retarget.core.metrics import (
    MeanCI,
    blendshape_distance,
    mean_ci,
    wbd_weights,
    weighted_blendshape_distance,
)
from face_retarget.core.model import ModelBundle
from face_retarget.core.robot import RobotDescription
from face_retarget.core.solver import (
    DEFAULT_SKIN_REFINE,
    INIT_STRATEGIES,
    PROJECTIONS,
    Retargeter,
    surrogate_distance,
)

Method = Callable[[np.ndarray], np.ndarray]
DEFAULT_HUMAN_SAMPLES = 300
DEFAULT_STEP_SWEEP = (0, 10, 25, 50, 100, 200, 400)


@dataclass
class EvaluationContext:
    """What method factories may use: the model, its training set, a seed."""

    retargeter: Retargeter
    train_commands: np.ndarray      # (M, C) actuator units
    train_targets: np.ndarray       # (M, 52) calibrated
    seed: int = 0

    @property
    def bundle(self) -> ModelBundle:
        return self.retargeter.bundle

    @property
    def robot(self) -> RobotDescription:
        return self.retargeter.robot


MethodFactory = Callable[[EvaluationContext], Method]
METHODS: dict[str, MethodFactory] = {}


def register_method(name: str, factory: MethodFactory, *, replace: bool = False) -> None:
    """Add a method to the registry: `factory(context)` returns the method's callable."""
    if name in METHODS and not replace:
        raise ValueError(f'method {name!r} is already registered')
    if name == 'oracle':
        raise ValueError("'oracle' is reserved: it re-applies the test set's own commands")
    METHODS[name] = factory


def _inverse_nn(ctx: EvaluationContext) -> Method:
    info = ctx.bundle.metadata.get('inverse_nn')
    state = ctx.bundle.extra_state.get('inverse_nn')
    if not info or not state:
        raise ValueError('the model file has no inverse network (train it with `train`)')
    return InverseNetworkBaseline(ctx.robot, inverse_network_from_state(info['architecture'], state))


register_method('random', lambda ctx: RandomBaseline(ctx.robot, seed=ctx.seed))
register_method('nearest_neighbour', lambda ctx: NearestNeighbourBaseline(
    ctx.robot, ctx.train_commands, ctx.train_targets))
register_method('linear_regression', lambda ctx: LinearRegressionBaseline(
    ctx.robot, ctx.train_commands, ctx.train_targets))
register_method('inverse_nn', _inverse_nn)
register_method('surrogate_adam', lambda ctx: ctx.retargeter.solve)
DEFAULT_METHODS = ('random', 'nearest_neighbour', 'linear_regression', 'inverse_nn',
                   'surrogate_adam')
BASELINES = ('random', 'nearest_neighbour', 'linear_regression', 'inverse_nn')


def _amortized(name: str) -> MethodFactory:
    def factory(ctx: EvaluationContext) -> Method:
        from face_retarget.core.amortized import amortized_methods, has_amortized

        if not has_amortized(ctx.bundle):
            raise ValueError(f'{name}: the model file has no amortized network '
                             '(add one with face-retarget train-amortized)')
        return amortized_methods(ctx.bundle)[name]
    return factory


for _name in AMORTIZED_METHODS:
    register_method(_name, _amortized(_name))


def default_methods(bundle: ModelBundle) -> tuple[str, ...]:
    """The paper's methods, plus the amortized ones when the model file carries the network."""
    from face_retarget.core.amortized import has_amortized

    return DEFAULT_METHODS + (AMORTIZED_METHODS if has_amortized(bundle) else ())


def build_methods(context: EvaluationContext, names: Iterable[str] | None = None) -> dict[str, Method]:
    """Callables for the named methods (default: the paper's baselines and surrogate_adam)."""
    names = list(DEFAULT_METHODS if names is None else names)
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ValueError(f'unknown method(s) {unknown}; registered: {sorted(METHODS)}')
    return {name: METHODS[name](context) for name in names}


# ---- targets ---------------------------------------------------------------------------------
@dataclass
class RobotSplit:
    """The model's held-out test split of its collection: targets and ground-truth commands."""

    context: EvaluationContext
    test_targets: np.ndarray
    test_commands: np.ndarray
    val_targets: np.ndarray
    weights: np.ndarray             # wBD weights over robot.blendshape_indices


def model_split(retargeter: Retargeter, data: CollectionData, seed: int = 0) -> RobotSplit:
    """Re-create the model's train/val/test split of `data` (its recorded split seed)."""
    robot = retargeter.robot
    if data.robot.fingerprint() != robot.fingerprint():
        raise ValueError(
            f'collection is for robot {data.robot.name!r} ({data.robot.fingerprint()}), the model '
            f'for {robot.name!r} ({robot.fingerprint()})')
    training = retargeter.bundle.metadata.get('training') or {}
    split_seed = int(training.get('split_seed', 0))
    sizes = training.get('split_sizes')
    train, val, test = split_indices(len(data), split_seed)
    if sizes and [train.size, val.size, test.size] != list(sizes):
        raise ValueError(
            f'collection has {len(data)} samples, split {train.size}/{val.size}/{test.size}; the '
            f'model was trained on a split of {sizes}: not the bag it was trained on')
    # Targets are re-calibrated with the model's own robot default (what the surrogate learnt).
    targets = calibrate(data.observed, retargeter.robot_default)
    context = EvaluationContext(retargeter, data.commands[train], targets[train], seed=seed)
    weights = wbd_weights(targets[train], robot.blendshape_indices)
    return RobotSplit(context, targets[test], data.commands[test], targets[val], weights)


def human_targets(
    recording: Recording, samples: int = DEFAULT_HUMAN_SAMPLES, calibration_start: float = 0.0
) -> np.ndarray:
    """A take's calibrated targets, evenly subsampled after the calibration second.

    Calibration as in the paper's app: 10 frames at 0.1 s intervals from `calibration_start`,
    refused if they vary too much (CalibrationError); targets = frames - neutral, clipped.
    """
    if samples < 1:
        raise ValueError(f'samples must be at least 1, got {samples}')
    idx = calibration_frame_indices(recording.times, start=calibration_start)
    neutral = neutral_from_frames(recording.blendshapes[idx])
    after = np.flatnonzero(recording.times > recording.times[idx[-1]])
    if after.size == 0:
        raise ValueError(f'{recording.source}: no frames after the calibration second')
    pick = after[np.unique(np.linspace(0, after.size - 1, min(samples, after.size)).round()
                           .astype(np.int64))]
    return calibrate(recording.blendshapes[pick], neutral)


# ---- closed-loop measurement ---------------------------------------------------------------
@dataclass
class MethodResult:
    bd: MeanCI
    wbd: MeanCI
    ms_per_target: float
    per_blendshape: np.ndarray      # (52,) mean absolute error (0 outside the robot's shapes)

    def to_json(self) -> dict[str, float]:
        return {'bd': self.bd.mean, 'bd_ci': self.bd.ci, 'wbd': self.wbd.mean,
                'wbd_ci': self.wbd.ci, 'ms_per_target': self.ms_per_target}


@dataclass
class EvaluationResult:
    label: str
    n_targets: int
    methods: dict[str, MethodResult] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {'label': self.label, 'targets': self.n_targets,
                'methods': {name: r.to_json() for name, r in self.methods.items()}}

    def best(self, metric: str = 'bd', exclude: Sequence[str] = ('oracle',)) -> str:
        rows = {n: r for n, r in self.methods.items() if n not in exclude}
        return min(rows, key=lambda n: getattr(rows[n], metric).mean)


def closed_loop(backend: FaceBackend, commands: np.ndarray, robot_default: np.ndarray) -> np.ndarray:
    """Apply commands to the face and calibrate its reading with the robot default."""
    return calibrate(observe_checked(backend, commands), robot_default)


def measure(
    commands: np.ndarray, targets: np.ndarray, backend: FaceBackend, robot: RobotDescription,
    robot_default: np.ndarray, weights: np.ndarray, seconds: float = 0.0, name: str = 'method',
) -> MethodResult:
    """Closed-loop BD / wBD of given commands; refuses unsafe commands (range, skin)."""
    commands = np.asarray(commands, dtype=np.float64)
    if commands.shape != (targets.shape[0], robot.num_actuators):
        raise ValueError(f'{name}: returned shape {commands.shape}, expected '
                         f'{(targets.shape[0], robot.num_actuators)}')
    bad = robot.violations(commands)
    if bad.any():
        raise ValueError(f'{name}: {int(bad.sum())} command rows break a range or a skin pair')
    observed = closed_loop(backend, commands, robot_default)
    idx = robot.blendshape_indices
    per = np.zeros(52)
    per[idx] = np.abs(observed[:, idx] - targets[:, idx]).mean(axis=0)
    return MethodResult(
        bd=mean_ci(blendshape_distance(observed, targets, idx)),
        wbd=mean_ci(weighted_blendshape_distance(observed, targets, weights, idx)),
        ms_per_target=1000.0 * seconds / max(1, targets.shape[0]),
        per_blendshape=per,
    )


def evaluate_methods(
    methods: Mapping[str, Method],
    targets: np.ndarray,
    backend: FaceBackend,
    robot: RobotDescription,
    robot_default: np.ndarray,
    weights: np.ndarray,
    *,
    oracle_commands: np.ndarray | None = None,
    label: str = '',
    progress: Callable[[str], None] | None = None,
) -> EvaluationResult:
    """Run every method on the targets (one batch each, timed) and measure it in closed loop."""
    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    result = EvaluationResult(label, targets.shape[0])
    for name, method in methods.items():
        if progress:
            progress(name)
        start = time.perf_counter()
        commands = method(targets)
        seconds = time.perf_counter() - start
        result.methods[name] = measure(commands, targets, backend, robot, robot_default, weights,
                                       seconds, name)
    if oracle_commands is not None:
        result.methods['oracle'] = measure(oracle_commands, targets, backend, robot,
                                           robot_default, weights, 0.0, 'oracle')
    return result


# ---- solver studies --------------------------------------------------------------------------
def compare_solvers(
    retargeter: Retargeter,
    targets: np.ndarray,
    backend: FaceBackend,
    weights: np.ndarray,
    *,
    inits: Sequence[str] = INIT_STRATEGIES,
    projections: Sequence[str] = PROJECTIONS,
    skin_refines: Sequence[float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Start x projection x skin refinement: closed-loop BD / wBD, surrogate distance, time.

    The surrogate distance is that of the *sent* (rounded, skin-constrained) commands.
    """
    if skin_refines is None:
        skin_refines = sorted({0.0, retargeter.skin_refine or DEFAULT_SKIN_REFINE})
    rows = []
    robot = retargeter.robot
    for init in inits:
        for projection in projections:
            for refine in skin_refines:
                name = f'{init}/{projection}/refine {refine:g}'
                if progress:
                    progress(name)
                r = dataclasses.replace(retargeter, init=init, projection=projection,
                                        skin_refine=float(refine))
                start = time.perf_counter()
                commands = r.to_commands(r.solve_normalised(targets))
                seconds = time.perf_counter() - start
                m = measure(commands, targets, backend, robot, r.robot_default, weights, seconds,
                            name)
                rows.append({
                    'init': init, 'projection': projection, 'skin_refine': float(refine),
                    'bd': m.bd.mean, 'bd_ci': m.bd.ci, 'wbd': m.wbd.mean, 'wbd_ci': m.wbd.ci,
                    'surrogate_distance': float(surrogate_distance(
                        r.surrogate, robot.normalise(commands), targets,
                        robot.blendshape_indices).mean()),
                    'ms_per_target': m.ms_per_target,
                })
    return rows


def steps_sweep(
    retargeter: Retargeter,
    targets: np.ndarray,
    backend: FaceBackend,
    weights: np.ndarray,
    steps: Sequence[int] = DEFAULT_STEP_SWEEP,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """The paper's Fig. 4: closed-loop error and solve time against optimisation steps."""
    rows = []
    for n in steps:
        if progress:
            progress(f'{n} steps')
        r = dataclasses.replace(retargeter, steps=int(n))
        start = time.perf_counter()
        commands = r.solve(targets)
        seconds = time.perf_counter() - start
        m = measure(commands, targets, backend, r.robot, r.robot_default, weights, seconds,
                    f'{n} steps')
        rows.append({'steps': int(n), 'bd': m.bd.mean, 'bd_ci': m.bd.ci, 'wbd': m.wbd.mean,
                     'wbd_ci': m.wbd.ci, 'ms_per_target': m.ms_per_target})
    return rows


def best_solver(rows: Sequence[Mapping[str, Any]], metric: str = 'bd') -> Mapping[str, Any]:
    """The row with the lowest closed-loop error."""
    return min(rows, key=lambda row: row[metric])
