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

from face_retarget.data.dataset import CollectionData, split_indices
from face_retarget.data.livelink import Recording
from face_retarget.evaluation.methods import EvaluationContext, Method
from face_retarget.evaluation.metrics import (
    MeanCI,
    blendshape_distance,
    mean_ci,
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
    return RobotSplit(context, targets[test], data.commands[test], targets[val], weights,
                      retargeter.robot_default, ', '.join(data.sources))


def targets_split(retargeter: Retargeter, trained_on: CollectionData, targets_from: CollectionData,
                  split_seed: int = 0, seed: int = 0) -> RobotSplit:
    """Another collection's held-out split as the targets, whatever the model was trained on.

    Targets, wBD weights and the readings of the face are calibrated with `targets_from`'s
    own robot default, so every model scored on it meets the same settled targets. The
    baselines still learn from the model's own training split (`trained_on`).
    """
    for data in (trained_on, targets_from):
        if data.robot.fingerprint() != retargeter.robot.fingerprint():
            raise ValueError(f'{data.sources[0]}: collected on robot {data.robot.name!r} '
                             f'({data.robot.fingerprint()}), the model is for '
                             f'{retargeter.robot.name!r} ({retargeter.robot.fingerprint()})')
    own = model_split(retargeter, trained_on, seed=seed)
    train, val, test = split_indices(len(targets_from), split_seed)
    default = targets_from.robot_default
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
    """One method's closed-loop result: BD and wBD with CIs, time per target, per-shape error."""

    bd: MeanCI
    wbd: MeanCI
    ms_per_target: float
    per_blendshape: np.ndarray      # (52,) mean absolute error (0 outside the robot's shapes)

    def to_json(self) -> dict[str, float]:
        """The figures as plain floats for the results JSON."""
        return {'bd': self.bd.mean, 'bd_ci': self.bd.ci, 'wbd': self.wbd.mean,
                'wbd_ci': self.wbd.ci, 'ms_per_target': self.ms_per_target}


@dataclass
class EvaluationResult:
    """Every method's result on one set of targets (a robot test split or a human take)."""

    label: str
    n_targets: int
    methods: dict[str, MethodResult] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The result as plain data for the results JSON."""
        return {'label': self.label, 'targets': self.n_targets,
                'methods': {name: r.to_json() for name, r in self.methods.items()}}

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
    per = np.zeros(arkit.NUM_BLENDSHAPES)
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

