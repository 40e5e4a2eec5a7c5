"""Collection bags -> arrays: commands, raw and calibrated blendshapes, a seeded 8:1:1 split."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from face_retarget.data.bagio import BagError, bag_custom_data, read_multiarray_topic
from face_retarget.data.collection import COMMANDS_TOPIC, OBSERVED_TOPIC, ROBOT_DEFAULT_TOPIC
from face_retarget.face import arkit
from face_retarget.face.arkit import calibrate
from face_retarget.face.robot import RobotDescription, RobotDescriptionError, robot_from_yaml


@dataclass
class CollectionData:
    """A collection as arrays: commands, raw readings and the robot default, with provenance."""

    commands: NDArray[np.float64]        # (N, C) actuator units
    observed: NDArray[np.float64]        # (N, 52) raw readings
    robot_default: NDArray[np.float64]   # (52,) resting read-out
    robot: RobotDescription
    sources: tuple[str, ...]
    seed: int | None = None

    @property
    def targets(self) -> NDArray[np.float64]:
        """Calibrated readings: what the surrogate learns to predict."""
        return calibrate(self.observed, self.robot_default)

    def __len__(self) -> int:
        return int(self.commands.shape[0])


def load_collection_bag(path: str | Path) -> CollectionData:
    """One collection bag as arrays, commands paired with readings by timestamp; BagError saying why not."""
    path = Path(path)
    custom = bag_custom_data(path)
    text = custom.get('robot_description')
    if not text:
        raise BagError(f'{path}: no robot_description in the bag metadata: not a collection bag')
    try:
        robot = robot_from_yaml(text, f'{path} (robot_description)')
    except RobotDescriptionError as exc:
        raise BagError(str(exc)) from None
    t_cmd, commands = read_multiarray_topic(path, COMMANDS_TOPIC)
    t_obs, observed = read_multiarray_topic(path, OBSERVED_TOPIC)
    _, default = read_multiarray_topic(path, ROBOT_DEFAULT_TOPIC)
    if default.shape[0] == 0:
        raise BagError(f'{path}: no {ROBOT_DEFAULT_TOPIC} message')
    if commands.shape[0] == 0:
        raise BagError(f'{path}: no samples on {COMMANDS_TOPIC}')
    # Pair by timestamp: every command has the reading taken after it, same stamp.
    obs_index = {int(t): k for k, t in enumerate(t_obs)}
    pairs = [(k, obs_index[int(t)]) for k, t in enumerate(t_cmd) if int(t) in obs_index]
    if len(pairs) != len(t_cmd) or len(pairs) != len(t_obs):
        raise BagError(
            f'{path}: {len(t_cmd)} commands and {len(t_obs)} readings, {len(pairs)} paired'
        )
    ci, oi = np.array(pairs).T
    commands, observed = commands[ci].astype(np.float64), observed[oi].astype(np.float64)
    if commands.shape[1] != robot.num_actuators:
        raise BagError(
            f'{path}: commands have {commands.shape[1]} values, robot has {robot.num_actuators}'
        )
    if observed.shape[1] != arkit.NUM_BLENDSHAPES:
        raise BagError(f'{path}: readings have {observed.shape[1]} values, expected 52')
    seed = custom.get('seed')
    return CollectionData(
        commands=commands,
        observed=observed,
        robot_default=default.mean(axis=0).astype(np.float64),
        robot=robot,
        sources=(str(path),),
        seed=int(seed) if seed not in (None, '') else None,
    )


def load_collections(paths: Sequence[str | Path]) -> CollectionData:
    """One or more collection bags of the same robot, concatenated.

    Each bag keeps its own robot default: readings are re-expressed against the first bag's
    default so that calibrated targets stay consistent.
    """
    if not paths:
        raise ValueError('no bags given')
    parts = [load_collection_bag(p) for p in paths]
    first = parts[0]
    for part in parts[1:]:
        if part.robot.fingerprint() != first.robot.fingerprint():
            raise BagError(
                f'{part.sources[0]}: robot {part.robot.name!r} differs from '
                f'{first.sources[0]} ({first.robot.name!r}); cannot train on both'
            )
    if len(parts) == 1:
        return first
    observed = np.concatenate(
        [p.observed - p.robot_default + first.robot_default for p in parts]
    )
    return CollectionData(
        commands=np.concatenate([p.commands for p in parts]),
        observed=np.clip(observed, 0.0, 1.0),
        robot_default=first.robot_default,
        robot=first.robot,
        sources=tuple(s for p in parts for s in p.sources),
        seed=first.seed,
    )


PAPER_SPLIT = (8.0, 1.0, 1.0)     # train : validation : test
NO_TEST_SPLIT = (9.0, 1.0, 0.0)   # a model scored on other samples: train on 90%, validate on 10%


def recorded_split(training: Mapping[str, Any]) -> tuple[float, float, float]:
    """The split ratios a model's metadata['training'] records (files from before they were
    recorded were split the paper's 8:1:1)."""
    train, val, test = (float(r) for r in training.get('split_ratios', PAPER_SPLIT))
    return train, val, test


def model_split_indices(
    training: Mapping[str, Any], n: int, split_seed: int | None = None
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """A model's own train/validation/test split of an n-sample collection: its recorded
    ratios and, unless `split_seed` is given, its recorded split seed (metadata['training'])."""
    seed = int(training.get('split_seed', 0)) if split_seed is None else split_seed
    return split_indices(n, seed, recorded_split(training))


def check_split_ratios(ratios: Sequence[float]) -> tuple[float, float, float]:
    """(train, validation, test) as floats; ValueError unless all three are finite, train and
    validation above 0 and test 0 or more."""
    train, val, test = (float(r) for r in ratios)
    if not all(math.isfinite(r) for r in (train, val, test)) or train <= 0 or val <= 0 or test < 0:
        raise ValueError(f'split ratios must be (train > 0, validation > 0, test >= 0), got {ratios}')
    return train, val, test


def split_indices(
    n: int, seed: int, ratios: tuple[float, float, float] = PAPER_SPLIT
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Reproducible random train/validation/test index split (the paper's 8:1:1).

    A test ratio of 0 gives no test split (`NO_TEST_SPLIT`): for a model that is scored on
    another collection, whose own samples all go to training and validation."""
    if n < 3:
        raise ValueError(f'need at least 3 samples to split, got {n}')
    ratios = check_split_ratios(ratios)
    order = np.random.default_rng(seed).permutation(n)
    total = float(sum(ratios))
    n_val = max(1, round(n * ratios[1] / total))
    n_test = max(1, round(n * ratios[2] / total)) if ratios[2] else 0
    n_train = n - n_val - n_test
    return (
        np.sort(order[:n_train]),
        np.sort(order[n_train:n_train + n_val]),
        np.sort(order[n_train + n_val:]),
    )
