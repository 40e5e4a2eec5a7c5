"""The demo's settle study: robot time and accuracy of auto settling against settled readings.

The demo's collection settles automatically (`data.settle`). Here the same commands (same
seed) are read once more as settled readings (the face's own `observe`, what a wait of
`settle_time` after every command gives, the paper's procedure), a model is trained on each
with the same grid, and both are scored on the settled collection's held-out split and on the
human takes, calibrated alike (`evaluate --targets`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from face_retarget.cli.common import face_from_args, settled_face_from_args
from face_retarget.cli.evaluate import run_evaluation
from face_retarget.cli.train import train_from_args
from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.collection import collect
from face_retarget.data.dataset import load_collections
from face_retarget.data.settle import CALIBRATION_SAMPLES
from face_retarget.evaluation.closed_loop import EvaluationResult, targets_split
from face_retarget.face.backend import is_timed
from face_retarget.face.robot import RobotDescription
from face_retarget.method.model import save_model
from face_retarget.method.solver.retargeter import load_retargeter

GOAL_TIME_FRACTION = 0.25      # issue 11: robot time at most 1/4 of the fixed wait
GOAL_BD_RATIO = 1.02           # ... and BD within 2% of a model trained on settled readings


def settle_study(args: argparse.Namespace, robot: RobotDescription, auto_bag: Path,
                 auto_model: Path, humans: list[str]) -> tuple[str, dict[str, Any]]:
    """(Markdown section, JSON) of the study, or a sentence saying why it was not run."""
    face = face_from_args(args, robot)
    meta = bag_custom_data(auto_bag)
    if not is_timed(face) or meta.get('settle') != 'auto':
        return ('Not run: the face has no timed protocol, so nothing settles in time.', {})
    out = Path(args.out)
    settled_bag, settled_model = out / 'collection_settled', out / 'model_settled.pt'
    start = time.perf_counter()
    with tqdm(total=args.samples, desc='collect settled', unit='sample', file=sys.stderr,
              disable=args.quiet) as bar:
        collect(face, robot, settled_bag, args.samples, seed=args.collect_seed,
                resume=settled_bag.exists(), face_spec=args.face, progress=bar.update,
                settle='observe')
    if not settled_model.exists():
        inverse_grid = args.inverse_grid
        args.inverse_grid = 'none'         # only the surrogates are compared
        try:
            save_model(settled_model, train_from_args(args, [str(settled_bag)], quiet=args.quiet))
        finally:
            args.inverse_grid = inverse_grid
    targets = load_collections([settled_bag])
    methods = args.methods
    args.methods = ['surrogate_adam']
    results: dict[str, list[EvaluationResult]] = {}
    try:
        for name, path, bag in (('auto', auto_model, auto_bag), ('settled', settled_model, settled_bag)):
            retargeter = load_retargeter(path, robot=robot)
            split = targets_split(retargeter, load_collections([bag]), targets, seed=args.seed)
            run = run_evaluation(args, retargeter, split, settled_face_from_args(args, robot),
                                 robot_split=True, humans=humans, plots_dir=None,
                                 face_label=args.face)
            results[name] = run.results
    finally:
        args.methods = methods
    seconds = time.perf_counter() - start
    return _report(meta, robot, results, args.samples, seconds)


def _report(meta: dict[str, str], robot: RobotDescription,
            results: dict[str, list[EvaluationResult]], samples: int,
            seconds: float) -> tuple[str, dict[str, Any]]:
    robot_seconds = float(meta['robot_seconds'])
    # The paper's procedure: settle_time after each command, then one camera frame.
    frame = 1.0 / 60.0
    fixed_seconds = samples * (robot.settle_time + frame)
    fraction = robot_seconds / fixed_seconds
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
        f'The paper\'s fixed wait ({robot.settle_time:g} s, then one frame) would take '
        f'{fixed_seconds:.0f} s ({fixed_seconds / 3600:.2f} h): auto uses **{fraction:.3f}** of '
        f'it (goal: at most {GOAL_TIME_FRACTION:g}).',
        '',
        'Both surrogates (same grid, same commands) are scored with surrogate_adam on the settled '
        "collection's held-out split and the human takes, readings calibrated with the settled "
        "collection's robot default:",
        '',
        '| targets | BD, trained on settled readings | BD, trained on auto readings | ratio '
        '[paired 95% interval] |',
        '| --- | --- | --- | --- |',
    ]
    data: dict[str, Any] = {'robot_seconds': robot_seconds, 'fixed_seconds': fixed_seconds,
                            'time_fraction': fraction, 'rows': []}
    ratios = []
    for settled, auto in zip(results['settled'], results['auto']):
        s, a = settled.methods['surrogate_adam'], auto.methods['surrogate_adam']
        # the same targets for both models, so the ratio is judged paired (a hard stretch of a
        # take is hard for both and cancels)
        ratio = settled.interval.ratio_interval(a.bd_per_target, s.bd_per_target)
        ratios.append(ratio)
        label = settled.label.split(': ', 1)[-1]
        lines.append(f'| {label} | {s.bd} | {a.bd} | {ratio} |')
        data['rows'].append({'targets': label, 'bd_settled': s.bd.mean, 'bd_auto': a.bd.mean,
                             'ratio': ratio.ratio, 'ratio_interval': ratio.to_json()})
    worst = max(ratios, key=lambda r: r.ratio)
    met = fraction <= GOAL_TIME_FRACTION and worst.ratio <= GOAL_BD_RATIO
    lines += ['', 'Ratio intervals: paired percentile bootstrap of the ratio of mean BDs, the '
                  'two models resampled on the same targets (independent robot targets one by '
                  'one; a take\'s frames in blocks over time, as its own interval).',
              '', f'Goal (robot time <= {GOAL_TIME_FRACTION:g} of the fixed wait, BD within '
                  f'{(GOAL_BD_RATIO - 1) * 100:.0f}%): **{"met" if met else "NOT met"}** '
                  f'(time {fraction:.3f}, worst BD ratio {worst}: {worst.verdict(GOAL_BD_RATIO)}'
                  f'). Study wall time {seconds:.0f} s.']
    data['met'] = met
    return '\n'.join(lines), data
