"""The disk fills during a collection: `face-retarget collect` and the `collector` node run in a
child process whose RLIMIT_FSIZE is low (SIGXFSZ ignored, so a write past it fails with EFBIG
as a full disk fails with ENOSPC), then again without the limit with --resume.

The limit sits a little above one checkpoint file, so the files of each checkpoint still fit
and the growing metadata.yaml is what runs out part-way. What must hold: the run stops with
one clear error naming the bag and the space; the bag opens, holding exactly the samples of
its last checkpoint (equal to the first samples of an uninterrupted draw); the collector node
stays alive; after "space returns" (the limit lifted) the resumed run completes the bag
exactly: every sample once, equal to an uninterrupted collection.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_retarget.data.bagio import iter_messages
from face_retarget.data.collection import COMMANDS_TOPIC, collect, sample_commands_at
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.backend import resolve_face
from face_retarget.face.robot import load_robot
from face_retarget.reliability import CheckResult, register
from face_retarget.reliability.collector import FACE, bag_info_problems, committed
from face_retarget.testing.processes import VENV_BIN, NodeProcess, exit_problems, ros_domain
from face_retarget.testing.waiting import wait_until

CHECKPOINT_EVERY = 2   # checkpoint files stay ~9 KB (schemas, robot); metadata grows per one
# Run as `python -c LIMITED LIMIT PROGRAM ARGS...`: the limit, SIGXFSZ ignored, then exec.
LIMITED = ('import os, resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); '
           'n = int(sys.argv[1]); resource.setrlimit(resource.RLIMIT_FSIZE, (n, n)); '
           'os.execv(sys.argv[2], sys.argv[2:])')


@dataclass
class DiskFull:
    """One collection that ran out of space and was resumed."""

    who: str
    samples: int
    limit: int = 0
    kept: int = 0                 # samples the bag held after the failure
    error: str = ''               # the error it stopped with
    bag_ok_after_failure: bool = False
    alive_after_failure: bool | None = None   # the collector node only
    complete_exactly: bool = False
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Stopped mid-way with the clear error, bag intact, then completed exactly."""
        return (0 < self.kept < self.samples and self.bag_ok_after_failure
                and 'not written' in self.error and 'free' in self.error
                and self.alive_after_failure is not False and self.complete_exactly
                and not self.problems)


def _limited(limit: int, program: Path) -> list[str]:
    return [str(VENV_BIN / 'python'), '-c', LIMITED, str(limit), str(program)]


def segment_bytes(workdir: Path, seed: int) -> int:
    """The size of one checkpoint's file, from a scratch collection of one checkpoint (in this
    process: the same writer and metadata as `collect --face sim`)."""
    robot = load_robot()
    bag = workdir / f'scratch_{seed}'
    collect(resolve_face('sim', robot, seed), robot, bag, CHECKPOINT_EVERY, seed,
            checkpoint_every=CHECKPOINT_EVERY, face_spec='sim', settle='observe')
    return max(f.stat().st_size for f in bag.glob('*.mcap'))


def _check_bag(r: DiskFull, bag: Path, expected: np.ndarray, *, complete: bool) -> bool:
    problems = bag_info_problems(bag)
    got = load_collection_bag(bag).commands if not problems else np.zeros((0, 0))
    n = len(got)
    if complete:
        stamps = [s for _, s, _ in iter_messages(bag, [COMMANDS_TOPIC])]
        if len(stamps) != len(set(stamps)):
            problems.append('a sample recorded twice')
        if not np.array_equal(got, expected):
            problems.append(f'{n} samples, not those of an uninterrupted collection')
    else:
        if n != committed(bag):
            problems.append(f'holds {n} samples, its metadata says {committed(bag)}')
        if not np.array_equal(got, expected[:n]):
            problems.append('its samples differ from the first of an uninterrupted draw')
    r.problems += [f'{r.who}: {p}' for p in problems]
    return not problems


def cli_disk_full(workdir: Path, samples: int, seed: int = 7) -> DiskFull:
    """`face-retarget collect` out of space, then --resume."""
    r = DiskFull('face-retarget collect', samples)
    r.limit = int(1.3 * segment_bytes(workdir, seed))
    bag = workdir / 'cli_bag'
    expected = sample_commands_at(load_robot(), seed, 0, samples)
    cmd = ['collect', '--face', 'sim', '--settle', 'observe', '--samples', str(samples),
           '--seed', str(seed), '--checkpoint-every', str(CHECKPOINT_EVERY), '--out', str(bag),
           '--quiet']
    full = subprocess.run(_limited(r.limit, VENV_BIN / 'face-retarget') + cmd,
                          capture_output=True, text=True, timeout=300)
    r.error = full.stderr.strip().splitlines()[-1] if full.stderr.strip() else ''
    if full.returncode != 2 or 'Traceback' in full.stderr:
        r.problems.append(f'collect: exit {full.returncode}, {full.stderr.strip()[-300:]}')
    r.kept = committed(bag)
    r.bag_ok_after_failure = _check_bag(r, bag, expected, complete=False)
    resumed = subprocess.run([str(VENV_BIN / 'face-retarget'), *cmd, '--resume'],
                             capture_output=True, text=True, timeout=300)
    r.problems += exit_problems('collect --resume', resumed.returncode, resumed.stderr)
    r.complete_exactly = _check_bag(r, bag, expected, complete=True)
    return r


def collector_disk_full(workdir: Path, samples: int, limit: int, seed: int = 8) -> DiskFull:
    """The collector node out of space (it must stay up), then started again to resume."""
    r = DiskFull('collector node', samples, limit)
    bag = workdir / 'collector_bag'
    expected = sample_commands_at(load_robot(), seed, 0, samples)
    # settle_time caps each sample's wait (the plumbing face settles at once) and makes the
    # stall limit 2 x settle_time: generous, so a busy machine's hiccup is not a stalled camera.
    params = {'out': str(bag), 'samples': samples, 'seed': seed, 'settle_time': 0.25,
              'checkpoint_every': CHECKPOINT_EVERY}
    with ros_domain() as domain_id:
        face = [NodeProcess(name, domain_id, p, log_dir=workdir) for name, p in FACE]
        try:
            collector = NodeProcess(sys.executable, domain_id, params, log_dir=workdir,
                                    args=_limited(limit, VENV_BIN / 'collector')[1:])
            try:
                out = collector.wait_for_output('collection stopped', timeout=240)
                line = next(line for line in out.splitlines() if 'collection stopped' in line)
                r.error = line[line.index('collection stopped'):]
                # Still up a moment later: it stopped collecting, it did not exit.
                r.alive_after_failure = not wait_until(lambda: not collector.alive(), 2.0)
            finally:
                code, log = collector.stop()
            if 'Traceback' in log:
                r.problems.append('collector: traceback in its log')
            r.kept = committed(bag)
            r.bag_ok_after_failure = _check_bag(r, bag, expected, complete=False)
            again = NodeProcess('collector', domain_id, params, log_dir=workdir)
            code, log = again.wait(240)
            failed = exit_problems('collector (resumed)', code, log)
            r.problems += failed + [line for line in log.splitlines()
                                    if failed and 'collection stopped' in line]
            r.complete_exactly = _check_bag(r, bag, expected, complete=True)
        finally:
            for node in face:
                node.stop()
    return r


def _describe(r: DiskFull) -> str:
    alive = '' if r.alive_after_failure is None else \
        f'; node alive after it: {"yes" if r.alive_after_failure else "NO"}'
    return (f'{r.who}: file size limit {r.limit} bytes; stopped with {r.kept} of {r.samples} '
            f'samples kept{alive}; bag intact after the failure: '
            f'{"yes" if r.bag_ok_after_failure else "NO"}; resumed without the limit, complete '
            f'and exactly an uninterrupted collection: {"yes" if r.complete_exactly else "NO"}; '
            f'the error: `{r.error[-400:]}`')


@register('disk_full')
def check_disk_full(quick: bool, workdir: Path) -> CheckResult:
    """Collections that run out of space, by the CLI and by the collector node, then resumed."""
    samples = 100 if quick else 150   # the limit runs out after about 55
    cli = cli_disk_full(workdir, samples)
    node = collector_disk_full(workdir, samples, cli.limit)
    results = [cli, node]
    return CheckResult(
        name='disk_full',
        what='2 collections (face-retarget collect, the collector node) in a process whose '
             'file size limit runs out part-way, then resumed',
        survived=all(r.ok for r in results),
        lost=f'{sum(not r.complete_exactly for r in results)} bags not completed exactly',
        rerun='face-retarget reliability --only disk_full',
        details=[f'checkpoint every {CHECKPOINT_EVERY} samples; RLIMIT_FSIZE about 1.3 '
                 'checkpoint files, so the metadata outgrows it part-way (SIGXFSZ ignored: '
                 'writes fail with EFBIG, as a full disk fails with ENOSPC)',
                 *[_describe(r) for r in results],
                 *[p for r in results for p in r.problems]],
    )
