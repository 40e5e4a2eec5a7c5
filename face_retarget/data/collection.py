"""Automatic data collection (the paper, section III-A), written to a resumable split bag.

Sample i's commands come from its own generator seeded by (seed, i), so a resumed collection
draws exactly the commands an uninterrupted one would have: resuming neither repeats nor skips.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from face_retarget.data.bagio import (
    BagError,
    SplitBagWriter,
    Topic,
    encode_multiarray,
)
from face_retarget.face.backend import FaceBackend, observe_checked
from face_retarget.face.robot import RobotDescription

COMMANDS_TOPIC = 'commands/applied'
OBSERVED_TOPIC = 'blendshapes/observed'
ROBOT_DEFAULT_TOPIC = 'blendshapes/robot_default'
RAW_TOPIC = 'blendshapes/raw'
COLLECTION_TOPICS = (Topic(COMMANDS_TOPIC), Topic(OBSERVED_TOPIC), Topic(ROBOT_DEFAULT_TOPIC))
DEFAULT_READS = 10


def sample_commands_at(
    robot: RobotDescription, seed: int, start: int, count: int
) -> NDArray[np.float64]:
    """Commands of samples start..start+count-1, each drawn from generator (seed, index)."""
    rows = [
        robot.sample_commands(np.random.default_rng([seed, index]), 1)[0]
        for index in range(start, start + count)
    ]
    return np.array(rows).reshape(count, robot.num_actuators)


def read_robot_default(
    backend: FaceBackend, robot: RobotDescription, reads: int = DEFAULT_READS
) -> NDArray[np.float64]:
    """The robot's resting read-out: mean of `reads` reads at the rest pose."""
    rest = np.repeat(robot.rest[None, :], reads, axis=0)
    default: NDArray[np.float64] = observe_checked(backend, rest).mean(axis=0)
    return default


@dataclass
class CollectionResult:
    """What `collect` did: the bag, its sample count, how many were new, whether it is complete."""

    path: Path
    samples: int          # total samples in the bag now
    new_samples: int      # collected by this call
    complete: bool


class _StampClock:
    """Unique, increasing timestamps: wall time, at least 1 ms after the previous one."""

    def __init__(self, last_ns: int = 0) -> None:
        self.last = last_ns

    def __call__(self) -> int:
        self.last = max(time.time_ns(), self.last + 1_000_000)
        return self.last


def collect(
    backend: FaceBackend,
    robot: RobotDescription,
    out: str | Path,
    samples: int,
    seed: int,
    *,
    resume: bool = False,
    checkpoint_every: int = 100,
    face_spec: str = '',
    progress: Callable[[int], None] | None = None,
) -> CollectionResult:
    """Collect `samples` (command, reading) pairs into the bag `out`.

    With `resume`, an interrupted collection is continued: it must have the same robot and seed.
    Every `checkpoint_every` samples are made durable; a crash loses at most the samples since.
    """
    if samples < 1:
        raise ValueError('samples must be at least 1')
    if checkpoint_every < 1:
        raise ValueError('checkpoint_every must be at least 1')
    out = Path(out)
    custom = {
        'robot_description': robot.to_yaml(),
        'robot_fingerprint': robot.fingerprint(),
        'robot_name': robot.name,
        'seed': str(seed),
        'samples_requested': str(samples),
        'face': face_spec,
        'sampling': 'uniform per actuator, one side of each antagonistic pair zeroed',
    }
    writer = SplitBagWriter(out, COLLECTION_TOPICS, resume=resume, custom_data=custom)
    done = 0
    last_stamp = 0
    previous = writer.existing_custom_data
    if previous:
        if previous.get('robot_fingerprint') != custom['robot_fingerprint']:
            raise BagError(
                f'{out}: collected for robot {previous.get("robot_name")!r} '
                f'({previous.get("robot_fingerprint")}), not this description; refusing to mix'
            )
        if previous.get('seed') != custom['seed']:
            raise BagError(f'{out}: collected with seed {previous.get("seed")}, not {seed}')
        done = int(previous.get('samples_committed', 0))
        meta = writer.metadata or {}
        last_stamp = int(meta['starting_time']['nanoseconds_since_epoch']) + int(
            meta['duration']['nanoseconds']
        )
    if done > samples:
        raise BagError(f'{out}: already holds {done} samples, more than the {samples} asked for')
    clock = _StampClock(last_stamp)
    if done == 0 and writer.metadata is None:
        default = read_robot_default(backend, robot)
        writer.write(ROBOT_DEFAULT_TOPIC, clock(), encode_multiarray(default, 'blendshapes'))
    start = done
    while done < samples:
        count = min(checkpoint_every, samples - done)
        commands = sample_commands_at(robot, seed, done, count)
        readings = observe_checked(backend, commands)
        for row_c, row_b in zip(commands, readings):
            stamp = clock()
            writer.write(COMMANDS_TOPIC, stamp, encode_multiarray(row_c, 'actuators'))
            writer.write(OBSERVED_TOPIC, stamp, encode_multiarray(row_b, 'blendshapes'))
        done += count
        writer.checkpoint({
            'samples_committed': str(done),
            'complete': str(done >= samples).lower(),
        })
        if progress:
            progress(count)
    if writer.metadata is None or writer.existing_custom_data.get('complete') != 'true':
        writer.checkpoint({'samples_committed': str(done), 'complete': 'true'})
    return CollectionResult(out, done, done - start, done >= samples)
