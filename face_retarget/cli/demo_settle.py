"""The demo's settle study: robot time and accuracy of auto settling against settled readings.

The demo's collection settles automatically (`data.settle`). Here the same commands (same
seed) are read once more as settled readings (the face's own `observe`, what a wait of
`settle_time` after every command gives, the paper's procedure), models are trained on each
with the same grid, and all are scored on the settled collection's held-out split and on the
human takes, calibrated alike (`evaluate --targets`).

Calibrated with what: each collection's robot default is the mean of 10 noisy frames at rest,
and each model learnt its own collection's default. Calibrating the targets with the settled
collection's default hands the settled models targets that share their default's noise. On
other20's robot targets the same eight models read auto / settled 1.019 calibrated with the
settled collection's default and 0.993 with the auto one's. So the verdict is taken on a
reference default that neither kind of model saw, the mean of `REFERENCE_READS` settled reads
at rest; the settled default's ratios stay beside it.

Beyond the paper, the same commands are read once more with `settle predict` (recorded as soon
as the approach to rest can be extrapolated, `data.settle`): its robot time, and its models
against the same settled ones, in a table of its own. It is opt-in, so the goal line above it
is auto's.

Two trained models differ even on the same readings (initial weights, batch order), by more
than the goal's 2% on a human take (2.5% on alex_rom_3 with two seeds). So each kind of reading
gets `--settle-seeds` models (default 4), one per initial-weights seed on the same split: the
goal is judged on the ratio of the seed-averaged BDs, and the first two settled models' own
ratio shows the training noise beside it.

Robot time is judged against the paper's fixed wait (1 s, then a frame), which is what the
issue's goal names. A robot whose description waits less (other20: 0.5 s) also gets its share
of that own wait, reported beside it and not judged: that share depends only on the cap the
description sets, not on the settling (the default face, given a 0.5 s `settle_time`, would
settle almost as it does, since only its calibration samples and the few that reach the cap
are read for the whole wait, and read about twice its share).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from face_retarget.cli.common import face_from_args, settled_face_from_args
from face_retarget.cli.evaluate import run_evaluation
from face_retarget.cli.train import train_from_args
from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.collection import collect, read_robot_default
from face_retarget.data.dataset import load_collections
from face_retarget.data.settle import CALIBRATION_SAMPLES, DEFAULT_FRAMES, PREDICT_LEFT_Z
from face_retarget.evaluation.closed_loop import EvaluationResult, model_mean, targets_split
from face_retarget.evaluation.metrics import RatioCI
from face_retarget.face.backend import is_timed
from face_retarget.face.robot import RobotDescription
from face_retarget.method.model import save_model
from face_retarget.method.solver.retargeter import load_retargeter

GOAL_TIME_FRACTION = 0.25      # issue 11: robot time at most 1/4 of the paper's fixed wait
GOAL_BD_RATIO = 1.02           # ... and BD within 2% of a model trained on settled readings
# 10 s of a 60 Hz camera: its noise is sqrt(60) below that of a collection's 10-frame default
REFERENCE_READS = 600
PAPER_SETTLE_TIME = 1.0        # s: the paper's fixed wait after every command
CALIBRATIONS = ('reference', 'settled')    # the verdict's, then the settled collection's own


def settle_study(args: argparse.Namespace, robot: RobotDescription, auto_bag: Path,
                 auto_model: Path, humans: list[str]) -> tuple[str, dict[str, Any]]:
    """(Markdown section, JSON) of the study, or a sentence saying why it was not run."""
    face = face_from_args(args, robot)
    meta = bag_custom_data(auto_bag)
    if not is_timed(face) or meta.get('settle') != 'auto':
        return ('Not run: the face has no timed protocol, so nothing settles in time.', {})
    out = Path(args.out)
    bags = {'auto': auto_bag, 'settled': out / 'collection_settled',
            'predict': out / 'collection_predict'}
    start = time.perf_counter()
    for readings, settle in (('settled', 'observe'), ('predict', 'predict')):
        with tqdm(total=args.samples, desc=f'collect {readings}', unit='sample',
                  file=sys.stderr, disable=args.quiet) as bar:
            collect(face_from_args(args, robot), robot, bags[readings], args.samples,
                    seed=args.collect_seed, resume=bags[readings].exists(), face_spec=args.face,
                    progress=bar.update, settle=settle)
    # the first seed's models are the demo's own (auto) and model_settled.pt, as before
    base = args.split_seed if args.init_seed is None else args.init_seed
    seeds = [base + k for k in range(args.settle_seeds)]
    models = {'auto': [auto_model] + [out / f'model_auto_init{s}.pt' for s in seeds[1:]],
              **{readings: [out / f'model_{readings}.pt']
                 + [out / f'model_{readings}_init{s}.pt' for s in seeds[1:]]
                 for readings in ('settled', 'predict')}}
    for readings, paths in models.items():
        for seed, path in zip(seeds, paths):
            if not path.exists():
                _train_surrogate(args, bags[readings], path, seed)
    # each bag read once: its models' training splits, and the settled one's targets
    collections = {readings: load_collections([bag]) for readings, bag in bags.items()}
    # only surrogate_adam's closed-loop BD is compared: none of the demo's solver studies,
    # which the demo runs once on its own model (they took most of the study's time)
    study = argparse.Namespace(**vars(args))
    study.methods = ['surrogate_adam']
    study.compare_solvers = study.steps_sweep = study.lr_sweep = False
    defaults = {'reference': read_robot_default(settled_face_from_args(args, robot), robot,
                                                REFERENCE_READS),
                'settled': collections['settled'].robot_default}
    results: dict[str, dict[str, list[list[EvaluationResult]]]] = {
        calibration: {readings: [] for readings in models} for calibration in CALIBRATIONS}
    for readings, paths in models.items():
        for path in paths:
            retargeter = load_retargeter(path, robot=robot)
            for calibration in CALIBRATIONS:
                split = targets_split(retargeter, collections[readings], collections['settled'],
                                      seed=args.seed, robot_default=defaults[calibration])
                run = run_evaluation(study, retargeter, split,
                                     settled_face_from_args(args, robot), robot_split=True,
                                     humans=humans, plots_dir=None, face_label=args.face)
                results[calibration][readings].append(run.results)
    seconds = time.perf_counter() - start
    gap = float(np.abs(defaults['reference'] - defaults['settled'])[robot.blendshape_indices]
                .sum())
    return _report(meta, robot, results, seeds, args.samples, seconds, gap,
                   bag_custom_data(bags['predict']))


def _train_surrogate(args: argparse.Namespace, bag: Path, path: Path, init_seed: int) -> None:
    """Train and save a surrogate on `bag` like the demo's, from initial-weights `init_seed`
    (only the surrogates are compared: no inverse baseline)."""
    saved = args.inverse_grid, args.init_seed
    args.inverse_grid, args.init_seed = 'none', init_seed
    try:
        save_model(path, train_from_args(args, [str(bag)], quiet=args.quiet))
    finally:
        args.inverse_grid, args.init_seed = saved


def _targets_row(settled_runs: list[EvaluationResult], other_runs: list[EvaluationResult],
                 seeds: list[int], kind: str = 'auto', noise_column: bool = True
                 ) -> tuple[RatioCI, str, list[str], dict[str, Any]]:
    """One set of targets, scored by every seed's pair of models (settled and `kind`): the
    seed-mean ratio, its table row (with the training noise when there are two seeds or
    more, unless `noise_column` is off: another table shows it), each seed's own row, and
    the JSON entry."""
    first = settled_runs[0]
    rule = first.interval
    # surrogate_adam's BD per target, averaged over the seeds' models
    (settled_ci, settled), (other_ci, other) = (
        model_mean([r.methods['surrogate_adam'] for r in runs], rule)
        for runs in (settled_runs, other_runs))
    # the same targets for every model, so the ratio is judged paired (a hard stretch of a
    # take is hard for all and cancels)
    ratio = rule.ratio_interval(other, settled)
    label = first.label.split(': ', 1)[-1]
    row = f'| {label} | {settled_ci["bd"]} | {other_ci["bd"]} | {ratio} |'
    entry: dict[str, Any] = {
        'targets': label, 'bd_settled': float(settled.mean()), f'bd_{kind}': float(other.mean()),
        'ratio': ratio.ratio, 'ratio_interval': ratio.to_json(), 'per_seed': []}
    if len(seeds) > 1:
        noise = rule.ratio_interval(settled_runs[1].methods['surrogate_adam'].bd_per_target,
                                    settled_runs[0].methods['surrogate_adam'].bd_per_target)
        if noise_column:
            row += f' {noise} |'
        entry['training_noise'] = noise.to_json()
    seed_rows = []
    for seed, s_run, o_run in zip(seeds, settled_runs, other_runs):
        s, o = s_run.methods['surrogate_adam'], o_run.methods['surrogate_adam']
        one = rule.ratio_interval(o.bd_per_target, s.bd_per_target)
        seed_rows.append(f'| {label} | {seed} | {s.bd} | {o.bd} | {one} |')
        entry['per_seed'].append({'init_seed': seed, 'bd_settled': s.bd.mean,
                                  f'bd_{kind}': o.bd.mean, 'ratio': one.ratio,
                                  'ratio_interval': one.to_json()})
    return ratio, row, seed_rows, entry


def fixed_wait_seconds(settle_time: float, samples: int) -> float:
    """Robot time of the paper's procedure: `settle_time` after each command, then a frame."""
    return samples * (settle_time + 1.0 / 60.0)


def time_fractions(settle_time: float, samples: int, robot_seconds: float
                   ) -> tuple[float, float]:
    """(share of the paper's fixed 1 s wait, the goal's; share of the robot's own fixed wait)."""
    return (robot_seconds / fixed_wait_seconds(PAPER_SETTLE_TIME, samples),
            robot_seconds / fixed_wait_seconds(settle_time, samples))


def wait_sentence(settle_time: float, samples: int, robot_seconds: float,
                  mode: str = 'auto') -> str:
    """What the paper's fixed wait would cost and `mode`'s share of it, the goal's measure; a
    robot whose own wait (its settle_time) is not the paper's 1 s gets that share too."""
    paper_share, own_share = time_fractions(settle_time, samples, robot_seconds)
    paper = fixed_wait_seconds(PAPER_SETTLE_TIME, samples)
    sentence = (f"The paper's fixed wait ({PAPER_SETTLE_TIME:g} s, then one frame) would take "
                f'{paper:.0f} s ({paper / 3600:.2f} h): {mode} uses **{paper_share:.3f}** of it '
                f'(goal: at most {GOAL_TIME_FRACTION:g}).')
    if settle_time == PAPER_SETTLE_TIME:
        return sentence
    own = fixed_wait_seconds(settle_time, samples)
    return (f"{sentence} This robot's own fixed wait, its settle_time ({settle_time:g} s, then "
            f'one frame), would take {own:.0f} s: {mode} uses {own_share:.3f} of that '
            '(reported, not judged: it measures the cap the description sets).')


def own_share_note(settle_time: float, own_fraction: float) -> str:
    """The goal line's aside for a robot whose own wait is not the paper's ('' when it is)."""
    if settle_time == PAPER_SETTLE_TIME:
        return ''
    return f"; {own_fraction:.3f} of this robot's own {settle_time:g} s wait"


def _report(meta: dict[str, str], robot: RobotDescription,
            calibrated: dict[str, dict[str, list[list[EvaluationResult]]]], seeds: list[int],
            samples: int, seconds: float, gap: float, predict_meta: dict[str, str]
            ) -> tuple[str, dict[str, Any]]:
    results = calibrated['reference']
    robot_seconds = float(meta['robot_seconds'])
    fixed_seconds = fixed_wait_seconds(PAPER_SETTLE_TIME, samples)
    fraction, own_fraction = time_fractions(robot.settle_time, samples, robot_seconds)
    k = len(seeds)
    seed_text = ', '.join(str(s) for s in seeds)
    noisy = k > 1
    lines = [
        f'The demo collection ({samples} samples) settled automatically: robot time '
        f'{robot_seconds:.0f} s ({robot_seconds / 3600:.2f} h), mean settle '
        f'{float(meta["settle_run_mean"]) * 1000:.0f} ms and p95 '
        f'{float(meta["settle_run_p95"]) * 1000:.0f} ms per sample (the first '
        f'{CALIBRATION_SAMPLES} samples of a run are read for the full '
        f'settle_time to measure the dead time and the time scale); '
        f'{meta["settle_run_capped"]} samples reached the cap. Dead time '
        f'{float(meta["settle_dead_time"]) * 1000:.0f} ms, time scale '
        f'{float(meta["settle_time_constant"]) * 1000:.0f} ms, stillness window '
        f'{meta["settle_window_frames"]} frames, camera noise (median) '
        f'{float(meta["camera_noise_median"]):.4f}.',
        '',
        wait_sentence(robot.settle_time, samples, robot_seconds),
        '',
        f'Surrogates (same grid, same commands, same split; {k} per kind of reading, initial '
        f'weights seed {seed_text}) are scored with surrogate_adam on the settled '
        "collection's held-out split and the human takes. Targets and readings are calibrated "
        f'with a reference robot default, the mean of {REFERENCE_READS} settled reads at rest, '
        "which neither kind of model was trained with (each collection's own default is the "
        f'mean of {DEFAULT_FRAMES} frames; the settled one is {gap:.3f} from the reference, L1 over the '
        "robot's shapes). BD is the mean over the seeds' models, target by target:",
        '',
        '| targets | BD, trained on settled readings | BD, trained on auto readings | auto / '
        'settled [paired 95% interval] |'
        + (f' training noise: settled seed {seeds[1]} / seed {seeds[0]} |' if noisy else ''),
        '| --- | --- | --- | --- |' + (' --- |' if noisy else ''),
    ]
    data: dict[str, Any] = {'robot_seconds': robot_seconds, 'fixed_seconds': fixed_seconds,
                            'time_fraction': fraction, 'own_time_fraction': own_fraction,
                            'init_seeds': seeds,
                            'reference_reads': REFERENCE_READS, 'reference_gap_l1': gap,
                            'rows': []}
    ratios, per_seed = [], []
    for i in range(len(results['settled'][0])):
        ratio, row, seed_rows, entry = _targets_row([runs[i] for runs in results['settled']],
                                                    [runs[i] for runs in results['auto']], seeds)
        ratios.append(ratio)
        lines.append(row)
        per_seed += seed_rows
        data['rows'].append(entry)
    worst = max(ratios, key=lambda r: r.ratio)
    met = fraction <= GOAL_TIME_FRACTION and worst.ratio <= GOAL_BD_RATIO
    lines += ['', "Calibrated instead with the settled collection's own robot default, which "
                  'the settled models were trained with (so its noise favours them):', '',
              '| targets | auto / settled, reference default | auto / settled, settled '
              "collection's default |", '| --- | --- | --- |']
    data['rows_settled_default'] = []
    for i, ratio in enumerate(ratios):
        own, _, _, entry = _targets_row(
            [runs[i] for runs in calibrated['settled']['settled']],
            [runs[i] for runs in calibrated['settled']['auto']], seeds)
        lines.append(f'| {entry["targets"]} | {ratio} | {own} |')
        data['rows_settled_default'].append(entry)
    lines += ['', 'Ratio intervals: paired percentile bootstrap of the ratio of mean BDs, the '
                  'models resampled on the same targets (independent robot targets one by '
                  'one; a take\'s frames in blocks over time, as its own interval). They cover '
                  'the targets, not the training: the training-noise column is how far two '
                  'models trained on the same readings fall apart.']
    if noisy:
        lines += ['', 'Each seed on its own (one model per kind of reading):', '',
                  '| targets | initial weights seed | BD, settled readings | BD, auto readings '
                  '| auto / settled [paired 95% interval] |',
                  '| --- | --- | --- | --- | --- |', *per_seed]
    lines += ['', f"Goal (robot time <= {GOAL_TIME_FRACTION:g} of the paper's fixed wait, BD "
                  f'within {(GOAL_BD_RATIO - 1) * 100:.0f}%, judged on the {k}-seed mean): '
                  f'**{"met" if met else "NOT met"}** '
                  f'(time {fraction:.3f}{own_share_note(robot.settle_time, own_fraction)}, '
                  f'worst BD ratio {worst}: {worst.verdict(GOAL_BD_RATIO)}).']
    data['met'] = met
    predict_lines, data['predict'] = _predict_section(predict_meta, robot, results, seeds,
                                                      samples)
    lines += ['', *predict_lines, '', f'Study wall time {seconds:.0f} s.']
    return '\n'.join(lines), data


def _predict_section(meta: dict[str, str], robot: RobotDescription,
                     results: dict[str, list[list[EvaluationResult]]], seeds: list[int],
                     samples: int) -> tuple[list[str], dict[str, Any]]:
    """settle predict against the same settled models (reference default): time and BD."""
    robot_seconds = float(meta['robot_seconds'])
    fraction, own_fraction = time_fractions(robot.settle_time, samples, robot_seconds)
    lines = [
        '**Beyond the paper: `--settle predict`** (opt-in). The same commands, each recorded '
        'as soon as a first-order tail fitted to the newest frames explains them and leaves '
        f'at most {PREDICT_LEFT_Z:g} sigma to extrapolate (`data.settle`): robot time '
        f'{robot_seconds:.0f} s ({robot_seconds / 3600:.2f} h), mean settle '
        f'{float(meta["settle_run_mean"]) * 1000:.0f} ms and p95 '
        f'{float(meta["settle_run_p95"]) * 1000:.0f} ms per sample; '
        f'{meta["settle_run_predicted"]} of {meta["settle_run_samples"]} samples were '
        f'extrapolated (tail fit of {meta["settle_predict_frames"]} frames), '
        f'{meta["settle_run_capped"]} reached the cap.',
        '',
        wait_sentence(robot.settle_time, samples, robot_seconds, 'predict'),
        '',
        f'Its {len(seeds)} models against the same settled ones (reference default, as above):',
        '',
        '| targets | BD, trained on settled readings | BD, trained on predicted readings | '
        'predict / settled [paired 95% interval] |',
        '| --- | --- | --- | --- |',
    ]
    data: dict[str, Any] = {'robot_seconds': robot_seconds, 'time_fraction': fraction,
                            'own_time_fraction': own_fraction, 'rows': []}
    ratios = []
    for i in range(len(results['settled'][0])):
        ratio, row, _, entry = _targets_row([runs[i] for runs in results['settled']],
                                            [runs[i] for runs in results['predict']], seeds,
                                            kind='predict', noise_column=False)
        ratios.append(ratio)
        lines.append(row)
        data['rows'].append(entry)
    worst = max(ratios, key=lambda r: r.ratio)
    data['met'] = met = fraction <= GOAL_TIME_FRACTION and worst.ratio <= GOAL_BD_RATIO
    lines += ['', f'The same goal for predict: **{"met" if met else "NOT met"}** (time '
                  f'{fraction:.3f}{own_share_note(robot.settle_time, own_fraction)}, worst BD '
                  f'ratio {worst}: {worst.verdict(GOAL_BD_RATIO)}).']
    return lines, data
