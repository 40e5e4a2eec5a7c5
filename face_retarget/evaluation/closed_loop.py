"""Closed-loop evaluation (paper, IV-B..E): targets and the BD / wBD of methods on a face.

Every method's commands are applied to the face backend (`observe_checked`), the reading is
calibrated with the model file's robot default and compared with the target over the robot's
blendshapes. `oracle` (robot faces only) re-applies the test set's own ground-truth commands.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from face_retarget.data.dataset import CollectionData, model_split_indices, split_indices
from face_retarget.data.livelink import Recording
from face_retarget.evaluation.methods import EvaluationContext, Method
from face_retarget.evaluation.metrics import (
    DEFAULT_BLOCK_SECONDS,
    IntervalRule,
    MeanCI,
    blendshape_distance,
    wbd_weights,
    weighted_blendshape_distance,
)
from face_retarget.face import arkit
from face_retarget.face.arkit import calibrate
from face_retarget.face.backend import FaceBackend, observe_checked
from face_retarget.face.robot import RobotDescription
from face_retarget.live.calibration import calibration_frame_indices, neutral_from_frames
from face_retarget.method.solver.retargeter import Retargeter

DEFAULT_HUMAN_SAMPLES = 300


@dataclass
class RobotSplit:
    """A collection's held-out test split: targets and ground-truth commands, and what the
    face's readings are calibrated with (the robot default the targets were calibrated with)."""

    context: EvaluationContext
    test_targets: np.ndarray
    test_commands: np.ndarray
    val_targets: np.ndarray
    weights: np.ndarray             # wBD weights over robot.blendshape_indices
    robot_default: np.ndarray       # (52,)
    source: str = ''


def model_split(retargeter: Retargeter, data: CollectionData, seed: int = 0) -> RobotSplit:
    """Re-create the model's train/val/test split of `data` (its recorded split seed and
    ratios; a model trained without a test split has no test targets here: see
    `targets_split`)."""
    robot = retargeter.robot
    if data.robot.fingerprint() != robot.fingerprint():
        raise ValueError(
            f'collection is for robot {data.robot.name!r} ({data.robot.fingerprint()}), the model '
            f'for {robot.name!r} ({robot.fingerprint()})')
    training = retargeter.bundle.metadata.get('training') or {}
    sizes = training.get('split_sizes')
    train, val, test = model_split_indices(training, len(data))
    if sizes and [train.size, val.size, test.size] != list(sizes):
        raise ValueError(
            f'collection has {len(data)} samples, split {train.size}/{val.size}/{test.size}; the '
            f'model was trained on a split of {sizes}: not the bag it was trained on')
    # Targets are re-calibrated with the model's own robot default (what the surrogate learnt).
    targets = calibrate(data.observed, retargeter.robot_default)
    context = EvaluationContext(retargeter, data.commands[train], targets[train], seed=seed)
    weights = wbd_weights(targets[train], robot.blendshape_indices)
    return RobotSplit(context, targets[test], data.commands[test], targets[val], weights,
                      retargeter.robot_default, ', '.join(data.sources))


def targets_split(retargeter: Retargeter, trained_on: CollectionData, targets_from: CollectionData,
                  split_seed: int = 0, seed: int = 0,
                  robot_default: np.ndarray | None = None) -> RobotSplit:
    """Another collection's held-out split as the targets, whatever the model was trained on.

    Targets, wBD weights and the readings of the face are calibrated with `targets_from`'s
    own robot default, so every model scored on it meets the same settled targets. The
    baselines still learn from the model's own training split (`trained_on`).

    `robot_default` (52,) calibrates them instead: a default measured apart from every
    collection compared. A collection's own default is the mean of a few noisy frames, and
    a model trained on that collection learnt the same noise, so calibrating with it favours
    that model over models from other collections.
    """
    for data in (trained_on, targets_from):
        if data.robot.fingerprint() != retargeter.robot.fingerprint():
            raise ValueError(f'{data.sources[0]}: collected on robot {data.robot.name!r} '
                             f'({data.robot.fingerprint()}), the model is for '
                             f'{retargeter.robot.name!r} ({retargeter.robot.fingerprint()})')
    own = model_split(retargeter, trained_on, seed=seed)
    train, val, test = split_indices(len(targets_from), split_seed)
    default = targets_from.robot_default if robot_default is None else np.asarray(
        robot_default, dtype=np.float64)
    if default.shape != (arkit.NUM_BLENDSHAPES,):
        raise ValueError(f'robot_default must have shape ({arkit.NUM_BLENDSHAPES},), got '
                         f'{default.shape}')
    if not np.isfinite(default).all():
        raise ValueError('robot_default holds NaN or inf')
    targets = calibrate(targets_from.observed, default)
    weights = wbd_weights(targets[train], retargeter.robot.blendshape_indices)
    return RobotSplit(own.context, targets[test], targets_from.commands[test], targets[val],
                      weights, default, ', '.join(targets_from.sources))


def human_targets(
    recording: Recording, samples: int = DEFAULT_HUMAN_SAMPLES, calibration_start: float = 0.0
) -> np.ndarray:
    """A take's calibrated targets, evenly subsampled after the calibration second.

    Calibration as in the paper's app: 10 frames at 0.1 s intervals from `calibration_start`,
    refused if they vary too much (CalibrationError); targets = frames - neutral, clipped.
    """
    return human_take(recording, samples, calibration_start)[0]


def human_take(
    recording: Recording, samples: int = DEFAULT_HUMAN_SAMPLES, calibration_start: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(targets (N, 52), their times (N,) in seconds): `human_targets` with the frame times,
    which the take's block-bootstrap interval needs."""
    neutral, pick = button_calibration(recording, samples, calibration_start)
    return calibrate(recording.blendshapes[pick], neutral), recording.times[pick]


def button_calibration(
    recording: Recording, samples: int = DEFAULT_HUMAN_SAMPLES, calibration_start: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(the neutral of the take's calibration second, indices of the evaluated frames): the
    paper's button (10 frames at 0.1 s, CalibrationError if they moved), then `samples` frames
    evenly spread over the rest of the take."""
    if samples < 1:
        raise ValueError(f'samples must be at least 1, got {samples}')
    idx = calibration_frame_indices(recording.times, start=calibration_start)
    neutral = neutral_from_frames(recording.blendshapes[idx])
    after = np.flatnonzero(recording.times > recording.times[idx[-1]])
    if after.size == 0:
        raise ValueError(f'{recording.source}: no frames after the calibration second')
    pick = after[np.unique(np.linspace(0, after.size - 1, min(samples, after.size)).round()
                           .astype(np.int64))]
    return neutral, pick


def take_interval(times: np.ndarray, block_seconds: float = DEFAULT_BLOCK_SECONDS,
                  source: str = 'the take') -> IntervalRule:
    """The block-bootstrap rule for a take's evaluated frames (IntervalError if too short)."""
    return IntervalRule.recording(times, block_seconds, what=source)


# ---- closed-loop measurement ---------------------------------------------------------------
@dataclass
class MethodResult:
    """One method's closed-loop result: BD and wBD with CIs, time per target, per-shape error."""

    bd: MeanCI
    wbd: MeanCI
    ms_per_target: float
    per_blendshape: np.ndarray      # (52,) mean absolute error (0 outside the robot's shapes)
    bd_per_target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wbd_per_target: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_json(self) -> dict[str, Any]:
        """The figures for the results JSON, with the per-target values behind the intervals."""
        return {'bd': self.bd.mean, 'bd_ci': self.bd.ci, 'wbd': self.wbd.mean,
                'wbd_ci': self.wbd.ci, 'ms_per_target': self.ms_per_target,
                'bd_per_target': [round(float(v), 6) for v in self.bd_per_target],
                'wbd_per_target': [round(float(v), 6) for v in self.wbd_per_target]}



def model_mean(results: Sequence[MethodResult], rule: IntervalRule
               ) -> tuple[dict[str, MeanCI], np.ndarray]:
    """Several models' results on the same targets (seeds of one method): BD and wBD per
    target averaged over the models, with their intervals under `rule`, and that BD per target."""
    if not results:
        raise ValueError('no models to average')
    bd = np.mean([r.bd_per_target for r in results], axis=0)
    wbd = np.mean([r.wbd_per_target for r in results], axis=0)
    return {'bd': rule.interval(bd), 'wbd': rule.interval(wbd)}, bd

@dataclass
class EvaluationResult:
    """Every method's result on one set of targets (a robot test split or a human take)."""

    label: str
    n_targets: int
    methods: dict[str, MethodResult] = field(default_factory=dict)
    interval: IntervalRule = field(default_factory=IntervalRule)
    notes: dict[str, str] = field(default_factory=dict)   # a method's own `description`

    @property
    def ci_method(self) -> str:
        """'normal' (independent targets) or 'block_bootstrap' (frames of a recording)."""
        return self.interval.method

    def interval_note(self) -> str:
        """The interval method and the sample count, as reports state them."""
        return self.interval.describe(self.n_targets)

    def to_json(self) -> dict[str, Any]:
        """The result as plain data for the results JSON."""
        out: dict[str, Any] = {
            'label': self.label, 'targets': self.n_targets, 'ci_method': self.ci_method,
            'interval': self.interval_note(), 'notes': dict(self.notes),
            'methods': {name: r.to_json() for name, r in self.methods.items()}}
        if self.interval.times is not None:
            out['block_seconds'] = self.interval.block_seconds
            out['target_times'] = [round(t, 4) for t in self.interval.times]
        return out

    def best(self, metric: str = 'bd', exclude: Sequence[str] = ('oracle',)) -> str:
        """Name of the method with the lowest mean `metric`, leaving out `exclude`."""
        rows = {n: r for n, r in self.methods.items() if n not in exclude}
        return min(rows, key=lambda n: getattr(rows[n], metric).mean)


def closed_loop(backend: FaceBackend, commands: np.ndarray, robot_default: np.ndarray) -> np.ndarray:
    """Apply commands to the face and calibrate its reading with the robot default."""
    return calibrate(observe_checked(backend, commands), robot_default)


def measure(
    commands: np.ndarray, targets: np.ndarray, backend: FaceBackend, robot: RobotDescription,
    robot_default: np.ndarray, weights: np.ndarray, seconds: float = 0.0, name: str = 'method',
    interval: IntervalRule | None = None,
) -> MethodResult:
    """Closed-loop BD / wBD of given commands; refuses unsafe commands (range, skin).

    `interval` says how the CIs are computed (default: independent targets)."""
    commands = np.asarray(commands, dtype=np.float64)
    if commands.shape != (targets.shape[0], robot.num_actuators):
        raise ValueError(f'{name}: returned shape {commands.shape}, expected '
                         f'{(targets.shape[0], robot.num_actuators)}')
    bad = robot.violations(commands)
    if bad.any():
        raise ValueError(f'{name}: {int(bad.sum())} command rows break a range or a skin pair')
    observed = closed_loop(backend, commands, robot_default)
    idx = robot.blendshape_indices
    per = np.zeros(arkit.NUM_BLENDSHAPES)
    per[idx] = np.abs(observed[:, idx] - targets[:, idx]).mean(axis=0)
    rule = interval or IntervalRule()
    bd = blendshape_distance(observed, targets, idx)
    wbd = weighted_blendshape_distance(observed, targets, weights, idx)
    return MethodResult(
        bd=rule.interval(bd), wbd=rule.interval(wbd),
        ms_per_target=1000.0 * seconds / max(1, targets.shape[0]),
        per_blendshape=per, bd_per_target=bd, wbd_per_target=wbd,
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
    interval: IntervalRule | None = None,
    solve_targets: np.ndarray | None = None,
    retargeted: np.ndarray | None = None,
) -> EvaluationResult:
    """Run every method on the targets (one batch each, timed) and measure it in closed loop.

    `interval`: how the CIs are computed (default: independent targets; a take's frames get
    `take_interval(times)`). `solve_targets` are what the methods are given when that differs
    from what the face is scored against (a neutral tracked on the fly, `evaluation.autocal`);
    rows where `retargeted` is False get the rest pose (no neutral known yet), scored alike.
    """
    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    given = targets if solve_targets is None else np.atleast_2d(
        np.asarray(solve_targets, dtype=np.float64))
    if given.shape != targets.shape:
        raise ValueError(f'solve_targets {given.shape} and targets {targets.shape} differ')
    solved = (np.ones(targets.shape[0], dtype=bool) if retargeted is None
              else np.asarray(retargeted, dtype=bool))
    if solved.shape != (targets.shape[0],):
        raise ValueError(f'retargeted mask of shape {solved.shape} for {targets.shape[0]} targets')
    rule = interval or IntervalRule()
    result = EvaluationResult(label, targets.shape[0], interval=rule)
    for name, method in methods.items():
        if progress:
            progress(name)
        if isinstance(getattr(method, 'description', None), str):
            result.notes[name] = method.description  # type: ignore[attr-defined]
        commands = np.repeat(robot.rest[None, :], targets.shape[0], axis=0)
        start = time.perf_counter()
        if solved.any():
            commands[solved] = method(given[solved])
        seconds = time.perf_counter() - start
        result.methods[name] = measure(commands, targets, backend, robot, robot_default, weights,
                                       seconds, name, rule)
    if oracle_commands is not None:
        result.methods['oracle'] = measure(oracle_commands, targets, backend, robot,
                                           robot_default, weights, 0.0, 'oracle', rule)
    return result

