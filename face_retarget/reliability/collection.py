"""Crash-safe collection: SIGKILL `face-retarget collect` at random moments, then resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from face_retarget.data.bagio import BagError, bag_custom_data, iter_messages
from face_retarget.data.collection import COMMANDS_TOPIC, sample_commands_at
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.robot import load_robot
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.processes import exit_problems

SLOW_FACE = 'face_retarget.reliability.faces:slow_sim'


def _committed(bag: Path) -> int:
    try:
        return int(bag_custom_data(bag).get('samples_committed', 0))
    except BagError:
        return 0  # killed before the first checkpoint: no metadata yet


def _collect_cmd(bag: Path, samples: int, seed: int, resume: bool) -> list[str]:
    cmd = [sys.executable, '-m', 'face_retarget.cli', 'collect', '--face', SLOW_FACE,
           '--samples', str(samples), '--seed', str(seed), '--checkpoint-every', '10',
           '--out', str(bag), '--quiet']
    return cmd + (['--resume'] if resume else [])


def kill_and_resume_trial(workdir: Path, trial: int, rng: np.random.Generator,
                          samples: int = 300, kills: int = 2) -> tuple[int, int, int, list[str]]:
    """One bag, killed `kills` times at random moments, then resumed to the end.

    Returns (samples lost, samples duplicated, kills that landed mid-collection, notes).
    """
    bag = workdir / f'trial_{trial}'
    env = dict(os.environ, FACE_RETARGET_SLOW_FACE_DELAY='0.003')
    robot = load_robot()
    expected = sample_commands_at(robot, trial, 0, samples)
    lost = 0
    landed = 0
    notes = []
    for k in range(kills + 1):
        proc = subprocess.Popen(_collect_cmd(bag, samples, trial, resume=k > 0), env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if k < kills:
            # The fault schedule: a random moment to kill it (process start is ~0.5 s of this).
            time.sleep(float(rng.uniform(0.6, 2.0)))
            before = _committed(bag)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            after = _committed(bag)
            landed += int(after < samples)
            # Everything listed before the kill must still be there and readable.
            if after < before:
                lost += before - after
            if after:
                got = load_collection_bag(bag).commands
                if not np.array_equal(got, expected[:len(got)]):
                    notes.append(f'trial {trial}: bag after kill {k} differs from the draw')
                    lost += len(got)
        else:
            _, err = proc.communicate(timeout=120)
            problems = exit_problems('face-retarget collect --resume', proc.returncode, err.decode())
            if problems:
                notes.append(f'trial {trial}: resume failed ({"; ".join(problems)}): '
                             f'{err.decode().strip()[-200:]}')
    data = load_collection_bag(bag)
    stamps = [s for _, s, _ in iter_messages(bag, [COMMANDS_TOPIC])]
    duplicated = len(stamps) - len(set(stamps)) + max(0, len(data.commands) - samples)
    if not np.array_equal(data.commands, expected):
        lost += samples - len(data.commands) if len(data.commands) < samples else 0
        notes.append(f'trial {trial}: final commands differ from an uninterrupted collection')
    return lost, duplicated, landed, notes


@register('collection_sigkill')
def check_collection_sigkill(quick: bool, workdir: Path) -> CheckResult:
    """SIGKILL `face-retarget collect` at random moments, resume, compare with an uninterrupted draw."""
    trials = 2 if quick else 10
    rng = np.random.default_rng(0)
    lost = duplicated = landed = 0
    notes: list[str] = []
    for trial in range(trials):
        t_lost, t_dup, t_landed, t_notes = kill_and_resume_trial(workdir, trial, rng)
        lost += t_lost
        duplicated += t_dup
        landed += t_landed
        notes += t_notes
    survived = lost == 0 and duplicated == 0 and not notes
    return CheckResult(
        name='collection_sigkill',
        what=f'{trials} collections of 300 samples, SIGKILL twice each at random moments '
             f'({landed} kills landed mid-collection), then --resume',
        survived=survived,
        lost=f'{lost} samples lost, {duplicated} duplicated',
        rerun='face-retarget reliability --only collection_sigkill',
        details=[
            'face: the virtual face slowed to 3 ms per read '
            f'(`--face {SLOW_FACE}`), checkpoint every 10 samples',
            'after each kill: the bag opens with rosbags, holds exactly the samples its metadata '
            'lists, and they equal the first samples of an uninterrupted draw',
            'after resume: all 300 samples, each once, equal to an uninterrupted collection',
            *notes,
        ],
    )
