"""Crash-safe collection through ROS: SIGKILL the `collector` node at random moments, restart.

The graph is `nikola_driver` + `virtual_face` (real processes) and the collector; each trial
kills the collector several times at random moments and starts it again on the same bag until
it finishes. After every kill the bag must open with rosbags, hold exactly the samples its
metadata lists (equal to the first samples of an uninterrupted draw) and have metadata that
`ros2 bag info` reads (`bag_info_problems`); at the end every sample is there exactly once.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from face_retarget.data.bagio import BagError, bag_custom_data, iter_messages, read_metadata
from face_retarget.data.collection import COMMANDS_TOPIC, sample_commands_at
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.robot import load_robot
from face_retarget.reliability import CheckResult, register
from face_retarget.testing.processes import NodeProcess, exit_problems, ros_domain
from face_retarget.testing.waiting import wait_until

FACE = [('nikola_driver', {'control_rate': 100.0, 'watchdog_timeout': 5.0}),
        ('virtual_face', {'camera_rate': 100.0, 'dynamics': False})]  # plumbing, not settling


def committed(bag: Path) -> int:
    """Samples the bag says are durable (0 before its first checkpoint)."""
    try:
        return int(bag_custom_data(bag).get('samples_committed', 0))
    except BagError:
        return 0  # killed before the first checkpoint: no metadata yet


def bag_info_problems(bag: Path) -> list[str]:
    """What `ros2 bag info` would trip over: version, storage, files, and every count."""
    try:
        meta = read_metadata(bag)
    except BagError as exc:
        return [str(exc)]
    problems = []
    if meta.get('version') != 9 or meta.get('storage_identifier') != 'mcap':
        problems.append(f'version {meta.get("version")} / storage {meta.get("storage_identifier")}')
    files = meta.get('relative_file_paths') or []
    problems += [f'listed file {f} missing' for f in files if not (bag / f).is_file()]
    if [f['path'] for f in meta.get('files', [])] != files:
        problems.append('files and relative_file_paths disagree')
    try:
        actual: dict[str, int] = {}
        for topic, _, _ in iter_messages(bag):
            actual[topic] = actual.get(topic, 0) + 1
    except BagError as exc:
        return [*problems, f'rosbags cannot read it: {exc}']
    listed = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    if listed != actual:
        problems.append(f'metadata counts {listed} != messages in the files {actual}')
    if meta.get('message_count') != sum(actual.values()) or \
            sum(f['message_count'] for f in meta.get('files', [])) != sum(actual.values()):
        problems.append('total message_count does not match the files')
    return problems


def kill_and_resume_trial(workdir: Path, trial: int, rng: np.random.Generator, samples: int,
                          kills: int) -> tuple[int, int, int, list[str]]:
    """One bag, the collector SIGKILLed `kills` times. Returns (lost, duplicated, landed, notes)."""
    robot = load_robot()
    bag = workdir / f'collector_trial_{trial}'
    expected = sample_commands_at(robot, 100 + trial, 0, samples)
    params = {'out': str(bag), 'samples': samples, 'seed': 100 + trial, 'settle_time': 0.03,
              'checkpoint_every': 10}
    lost = landed = 0
    notes: list[str] = []
    with ros_domain() as domain_id:
        face = [NodeProcess(name, domain_id, p, log_dir=workdir) for name, p in FACE]
        try:
            for k in range(kills + 1):
                collector = NodeProcess('collector', domain_id, params, log_dir=workdir)
                if k < kills:
                    # Wait for the first checkpoint of this run, then a random moment more
                    # (the fault schedule: when the kill lands, not a wait for anything).
                    start = committed(bag)
                    def progressed(before: int = start, node: NodeProcess = collector) -> bool:
                        return committed(bag) > before or not node.alive()

                    wait_until(progressed, 60)
                    time.sleep(float(rng.uniform(0.0, 0.5)))
                    before = committed(bag)
                    collector.kill()
                    after = committed(bag)
                    landed += int(after < samples)
                    lost += max(0, before - after)
                    problems = bag_info_problems(bag) if after else []
                    notes += [f'trial {trial} kill {k}: {p}' for p in problems]
                    if after:
                        got = load_collection_bag(bag).commands
                        if len(got) != after or not np.array_equal(got, expected[:len(got)]):
                            notes.append(f'trial {trial} kill {k}: bag differs from the draw')
                            lost += after
                else:
                    code, out = collector.wait(300)  # exits by itself when complete
                    problems = exit_problems('collector', code, out)
                    if problems:
                        notes.append(f'trial {trial}: last run: {"; ".join(problems)}: '
                                     f'{out.strip()[-300:]}')
        finally:
            for node in face:
                node.stop()
    data = load_collection_bag(bag)
    stamps = [s for _, s, _ in iter_messages(bag, [COMMANDS_TOPIC])]
    duplicated = len(stamps) - len(set(stamps)) + max(0, len(data.commands) - samples)
    lost += max(0, samples - len(data.commands))
    if not np.array_equal(data.commands, expected):
        notes.append(f'trial {trial}: final commands differ from an uninterrupted collection')
    if bag_custom_data(bag).get('complete') != 'true':
        notes.append(f'trial {trial}: bag not marked complete')
    notes += [f'trial {trial} final: {p}' for p in bag_info_problems(bag)]
    return lost, duplicated, landed, notes


@register('collector_sigkill')
def check_collector_sigkill(quick: bool, workdir: Path) -> CheckResult:
    """SIGKILL the collector node at random moments, restart it on the same bag, compare."""
    trials, samples, kills = (1, 60, 2) if quick else (4, 150, 3)
    rng = np.random.default_rng(1)
    lost = duplicated = landed = 0
    notes: list[str] = []
    for trial in range(trials):
        t_lost, t_dup, t_landed, t_notes = kill_and_resume_trial(workdir, trial, rng, samples, kills)
        lost += t_lost
        duplicated += t_dup
        landed += t_landed
        notes += t_notes
    return CheckResult(
        name='collector_sigkill',
        what=f'{trials} collections of {samples} samples through the collector node, SIGKILL '
             f'{kills} times each at random moments ({landed} kills landed mid-collection), '
             'restarted on the same bag',
        survived=lost == 0 and duplicated == 0 and not notes,
        lost=f'{lost} samples lost, {duplicated} duplicated',
        rerun='face-retarget reliability --only collector_sigkill',
        details=[
            'graph: nikola_driver (control_rate 100) + virtual_face (camera_rate 100) + collector '
            '(settle_time 0.03 s, checkpoint_every 10), each its own process',
            'kill moment: after the run\'s first new checkpoint plus a uniform 0-0.5 s',
            'after each kill: the bag opens with rosbags, its metadata is ros2-bag-info '
            'consistent (version 9, mcap, listed files exist, per-topic and total counts equal '
            'the messages in the files), and the samples equal the first ones of an '
            'uninterrupted draw',
            f'after the last restart: all {samples} samples, each once, marked complete',
            *notes,
        ],
    )
