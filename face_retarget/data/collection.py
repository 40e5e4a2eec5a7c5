"""Automatic data collection (the paper, section III-A), written to a resumable split bag.

Sample i's commands come from its own generator seeded by (seed, i), so a resumed collection
draws exactly the commands an uninterrupted one would have: resuming neither repeats nor skips.

A face with the timed protocol is read one command at a time (`data.timed`): with
`settle='auto'` until the camera shows it has come to rest, with `settle='predict'` as soon as
the approach to rest can be extrapolated (`data.settle`), with `settle='fixed'` after
`settle_time`, as the paper does (the default: `data.settle.DEFAULT_SETTLE`). The bag's
metadata then holds `settle` and `robot_seconds` (face-clock time from the first command to the
last recorded frame, summed over resumed runs) and the settle-time statistics. A face with only
`observe` is read in batches (`settle='observe'`: the backend settles itself; its robot time is
not measured).

Where the commands come from is a seam (`CommandSampler`): `RandomSampler` is the paper's rule
above; a strategy that learns while it collects (`face_retarget.sampling`) plugs in the same
way, and every row it proposes must obey the ranges and the skin rule before it is sent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, cast

import numpy as np
from numpy.typing import NDArray

from face_retarget.data.bagio import (
    BagError,
    BagSpaceError,
    SplitBagWriter,
    Topic,
    encode_multiarray,
)
from face_retarget.data.settle import DEFAULT_FRAMES, DEFAULT_SETTLE, SETTLE_MODES
from face_retarget.data.timed import SettleStats, TimedSampler, Warn
from face_retarget.face.backend import (
    FaceBackend,
    TimedFace,
    face_name,
    has_observe,
    is_timed,
    observe_checked,
)
from face_retarget.face.robot import RobotDescription

COMMANDS_TOPIC = 'commands/applied'
OBSERVED_TOPIC = 'blendshapes/observed'
ROBOT_DEFAULT_TOPIC = 'blendshapes/robot_default'
RAW_TOPIC = 'blendshapes/raw'
COLLECTION_TOPICS = (Topic(COMMANDS_TOPIC), Topic(OBSERVED_TOPIC), Topic(ROBOT_DEFAULT_TOPIC))
# How a collection reads each sample: a timed face's modes, or the face's own settled reading
COLLECT_SETTLE_MODES = (*SETTLE_MODES, 'observe')


def sample_commands_at(
    robot: RobotDescription, seed: int, start: int, count: int
) -> NDArray[np.float64]:
    """Commands of samples start..start+count-1, each drawn from generator (seed, index)."""
    rows = [
        robot.sample_commands(np.random.default_rng([seed, index]), 1)[0]
        for index in range(start, start + count)
    ]
    return np.array(rows).reshape(count, robot.num_actuators)


class CommandSampler(Protocol):
    """Where a collection's commands come from: the sampling-strategy seam of `collect`.

    `collect` calls `open` once (the bag folder, the custom_data it already held, the samples
    it holds), then `next_commands(start, limit)` for the rows of samples start.. (between 1
    and `limit` of them); `metadata()` goes into the bag's custom_data at every checkpoint.
    `sidecars` names files in the bag folder the sampler keeps its resume state in.
    """

    name: str
    sidecars: tuple[str, ...]

    def open(self, bag: Path, previous: dict[str, str], done: int) -> None:
        """Get ready to continue at sample `done`; refuse (BagError) a bag it cannot continue."""

    def next_commands(self, start: int, limit: int) -> NDArray[np.float64]:
        """Commands (n, C) of samples start..start+n-1, 1 <= n <= limit, in actuator units."""

    def metadata(self) -> dict[str, str]:
        """The strategy, its settings and its state, for the bag's custom_data."""


@dataclass
class RandomSampler:
    """The paper's rule (`sample_commands_at`): uniform commands, one side of each pair zeroed."""

    robot: RobotDescription
    seed: int
    name: str = 'random'
    sidecars: tuple[str, ...] = ()

    def open(self, bag: Path, previous: dict[str, str], done: int) -> None:
        """Nothing to restore: sample i is drawn from generator (seed, i)."""

    def next_commands(self, start: int, limit: int) -> NDArray[np.float64]:
        """Samples start..start+limit-1 of the seeded draw."""
        return sample_commands_at(self.robot, self.seed, start, limit)

    def metadata(self) -> dict[str, str]:
        """The strategy's name and rule."""
        return {'strategy': self.name,
                'sampling': 'uniform per actuator, one side of each antagonistic pair zeroed'}


def read_robot_default(
    backend: FaceBackend, robot: RobotDescription, reads: int = DEFAULT_FRAMES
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
    settle: str = 'observe'
    robot_seconds: float | None = None        # all runs (timed faces only)
    stats: SettleStats | None = None          # this run (timed faces only)


def settle_mode(backend: object, settle: str | None) -> str:
    """The settle mode for a backend: DEFAULT_SETTLE for a timed face, 'observe' without.

    'observe' may also be asked of a face with both protocols: its own settled reading.
    """
    if settle == 'observe' and has_observe(backend):
        return 'observe'
    if is_timed(backend):
        mode = settle or DEFAULT_SETTLE
        if mode not in SETTLE_MODES:
            raise ValueError(f'settle must be one of {SETTLE_MODES}, got {mode!r}')
        return mode
    if settle not in (None, 'observe'):
        raise ValueError(f'--settle {settle} needs a face with the timed protocol (camera_rate, '
                         f'apply(), read()); {face_name(backend)} has only observe()')
    if not has_observe(backend):
        raise ValueError(f'{face_name(backend)} has neither observe() nor the timed protocol')
    return 'observe'


class _StampClock:
    """Unique, increasing timestamps: wall time, at least 1 ms after the previous one."""

    def __init__(self, last_ns: int = 0) -> None:
        self.last = last_ns

    def __call__(self) -> int:
        self.last = max(time.time_ns(), self.last + 1_000_000)
        return self.last


def collect(
    backend: FaceBackend | TimedFace,
    robot: RobotDescription,
    out: str | Path,
    samples: int,
    seed: int,
    *,
    resume: bool = False,
    checkpoint_every: int = 100,
    face_spec: str = '',
    progress: Callable[[int], None] | None = None,
    settle: str | None = None,
    settle_time: float | None = None,
    warn: Warn | None = None,
    sampler: CommandSampler | None = None,
) -> CollectionResult:
    """Collect `samples` (command, reading) pairs into the bag `out`.

    With `resume`, an interrupted collection is continued: it must have the same robot, seed
    and settle mode. Every `checkpoint_every` samples are made durable; a crash loses at most
    the samples since. `settle` ('auto', 'predict', 'fixed'; default: DEFAULT_SETTLE) and
    `settle_time` (default: the robot description's) apply to timed faces. `sampler` chooses
    the commands (default: `RandomSampler`, the paper's rule); a resumed bag must have been
    collected with the same strategy.
    """
    if samples < 1:
        raise ValueError('samples must be at least 1')
    if checkpoint_every < 1:
        raise ValueError('checkpoint_every must be at least 1')
    out = Path(out)
    sampler = sampler or RandomSampler(robot, seed)
    custom = {
        'robot_description': robot.to_yaml(),
        'robot_fingerprint': robot.fingerprint(),
        'robot_name': robot.name,
        'seed': str(seed),
        'samples_requested': str(samples),
        'face': face_spec,
        **sampler.metadata(),
    }
    writer = SplitBagWriter(out, COLLECTION_TOPICS, resume=resume, custom_data=custom,
                            keep=sampler.sidecars)
    done = 0
    last_stamp = 0
    previous = writer.existing_custom_data
    # A resumed bag goes on the way it was collected, unless told otherwise (then refused).
    # (A bag from before settle modes existed was read with observe.)
    custom['settle'] = settle_mode(backend, settle or previous.get('settle', 'observe' if previous else None))
    writer.custom_data['settle'] = custom['settle']
    if previous:
        if previous.get('robot_fingerprint') != custom['robot_fingerprint']:
            raise BagError(
                f'{out}: collected for robot {previous.get("robot_name")!r} '
                f'({previous.get("robot_fingerprint")}), not this description; refusing to mix'
            )
        if previous.get('seed') != custom['seed']:
            raise BagError(f'{out}: collected with seed {previous.get("seed")}, not {seed}')
        if previous.get('settle', 'observe') != custom['settle']:
            raise BagError(f'{out}: collected with settle {previous.get("settle", "observe")!r}, '
                           f'not {custom["settle"]!r}; refusing to mix')
        # A bag from before strategies existed was collected with the paper's random rule.
        if previous.get('strategy', 'random') != sampler.name:
            raise BagError(f'{out}: collected with strategy {previous.get("strategy", "random")!r}, '
                           f'not {sampler.name!r}; refusing to mix')
        done = int(previous.get('samples_committed', 0))
        meta = writer.metadata or {}
        last_stamp = int(meta['starting_time']['nanoseconds_since_epoch']) + int(
            meta['duration']['nanoseconds']
        )
    if done > samples:
        raise BagError(f'{out}: already holds {done} samples, more than the {samples} asked for')
    clock = _StampClock(last_stamp)
    earlier_seconds = float(previous.get('robot_seconds', 0.0) or 0.0)
    sampler.open(out, previous, done)
    timed = None
    if custom['settle'] != 'observe':
        timed = TimedSampler(cast(TimedFace, backend), robot, custom['settle'], settle_time, warn)
    try:
        if timed is not None:
            default = timed.start()   # the rest pose, every run: the noise is measured again
        if done == 0 and writer.metadata is None:
            if timed is None:
                default = read_robot_default(cast(FaceBackend, backend), robot)
            writer.write(ROBOT_DEFAULT_TOPIC, clock(), encode_multiarray(default, 'blendshapes'))
        start = done
        while done < samples:
            commands = _checked_commands(sampler, robot, done, min(checkpoint_every, samples - done))
            count = commands.shape[0]
            try:
                if timed is None:
                    readings = iter(observe_checked(cast(FaceBackend, backend), commands))
                else:
                    readings = timed.readings(commands)
                for row_c, row_b in zip(commands, readings):
                    stamp = clock()
                    writer.write(COMMANDS_TOPIC, stamp, encode_multiarray(row_c, 'actuators'))
                    writer.write(OBSERVED_TOPIC, stamp, encode_multiarray(row_b, 'blendshapes'))
                    done += 1
            finally:
                # What was read before a fault is kept; nothing of the sample it hit is written.
                writer.checkpoint({'samples_committed': str(done),
                                   'complete': str(done >= samples).lower(),
                                   **sampler.metadata(),
                                   **_settle_metadata(timed, earlier_seconds)})
            if progress:
                progress(count)
        if writer.metadata is None or writer.existing_custom_data.get('complete') != 'true':
            writer.checkpoint({'samples_committed': str(done), 'complete': 'true'})
    except BagSpaceError as exc:
        kept = ((writer.metadata or {}).get('custom_data') or {}).get('samples_committed', '0')
        raise BagSpaceError(f'{exc}: {kept} of {samples} samples; make space, then resume it '
                            '(collect --resume, or start the collector again)') from None
    finally:
        if timed is not None:
            timed.close()
    total = None if timed is None else earlier_seconds + timed.stats.robot_seconds
    return CollectionResult(out, done, done - start, done >= samples, custom['settle'], total,
                            None if timed is None else timed.stats)


def _checked_commands(sampler: CommandSampler, robot: RobotDescription, start: int,
                      limit: int) -> NDArray[np.float64]:
    """The sampler's next rows, refused (ValueError) unless every one may be sent to the face."""
    commands = np.asarray(sampler.next_commands(start, limit), dtype=np.float64)
    if commands.ndim != 2 or not 1 <= commands.shape[0] <= limit \
            or commands.shape[1] != robot.num_actuators:
        raise ValueError(f'strategy {sampler.name!r} gave commands of shape {commands.shape} for '
                         f'at most {limit} samples of {robot.num_actuators} actuators')
    bad = robot.violations(commands)
    if bad.any():
        raise ValueError(f'strategy {sampler.name!r}: {int(bad.sum())} of {commands.shape[0]} '
                         'command rows break a range or the skin rule; nothing was sent')
    return commands


def _settle_metadata(sampler: TimedSampler | None, earlier_seconds: float) -> dict[str, str]:
    """custom_data of a timed collection: robot time (all runs) and this run's settle times."""
    if sampler is None:
        return {}
    s = sampler.stats
    times = np.asarray(s.settle_times)
    return {
        'robot_seconds': f'{earlier_seconds + s.robot_seconds:.3f}',
        'settle_time_cap': f'{sampler.cap:g}',
        'settle_run_samples': str(times.size),
        'settle_run_mean': f'{times.mean():.4f}' if times.size else '',
        'settle_run_p95': f'{np.percentile(times, 95):.4f}' if times.size else '',
        'settle_run_capped': str(s.capped),
        'settle_dead_time': f'{s.dead_time:.4f}',
        'settle_time_constant': f'{s.time_constant:.4f}',
        'settle_window_frames': str(s.window),
        'settle_predict_frames': str(s.predict_frames),
        'settle_run_predicted': str(s.predicted),
        'camera_noise_median': f'{s.noise_median:.5f}',
    }
