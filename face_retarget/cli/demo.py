"""`demo`: collect on the virtual face, train, evaluate (robot and human), write EVALUATION.md."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch
from tqdm import tqdm

from face_retarget.cli.common import (
    CliError,
    Subparsers,
    add_face_arguments,
    add_settle_arguments,
    face_from_args,
    robot_from_args,
    settled_face_from_args,
)
from face_retarget.cli.demo_settle import settle_study
from face_retarget.cli.evaluate import (
    add_evaluation_arguments,
    check_evaluation_arguments,
    run_evaluation,
)
from face_retarget.cli.train import (
    add_common_arguments,
    add_training_arguments,
    check_training_arguments,
    print_training_summary,
    set_threads,
    train_from_args,
    training_grids,
)
from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.collection import collect
from face_retarget.data.dataset import load_collections
from face_retarget.data.livelink import read_livelink_csv, recording_from_capture
from face_retarget.evaluation.autocal import calibration_study
from face_retarget.evaluation.closed_loop import model_split
from face_retarget.evaluation.faces import faces_section, human_take_faces
from face_retarget.evaluation.hard_face import paper_side_by_side
from face_retarget.evaluation.machine import machine_info
from face_retarget.evaluation.methods import build_methods
from face_retarget.evaluation.metrics import SIGMA_FLOOR_FRACTION
from face_retarget.evaluation.report import acceptance_markdown, linked_reports, write_markdown
from face_retarget.method.amortized_training import amortize_collection
from face_retarget.method.model import save_model
from face_retarget.method.solver.retargeter import load_retargeter
from face_retarget.method.training import GRIDS, grid_configs
from face_retarget.sampling.active import ActiveSettings
from face_retarget.sampling.curves import (
    DEFAULT_CURVE_DISTIL_TO,
    DEFAULT_SIZES,
    DEFAULT_TRAINING_SEEDS,
    CurveSpec,
    run_curves,
)
from face_retarget.sampling.curves_report import curves_json, curves_markdown, plot_curves

REPO = Path(__file__).resolve().parents[2]
# The workplace's shared data next to the checkout, or where FACE_RETARGET_SHARED says.
SHARED = Path(os.environ.get('FACE_RETARGET_SHARED', REPO.parent / 'shared'))
DEFAULT_HUMAN_DIR = SHARED / 'data' / 'human-arkit'
HUMAN_TAKES = ('alex_rom_3.csv', 'alex_rom_4.csv')
LIVELINK_CAPTURE = SHARED / 'data' / 'livelink' / 'dao.gesichter'
PAPER_TEXT = SHARED / 'paper' / 'retargeting-paper.txt'


def cmd_demo(args: argparse.Namespace) -> int:
    """`demo`: collect, train and evaluate on the virtual face; write EVALUATION.md."""
    check_evaluation_arguments(args)
    check_training_arguments(args)
    if args.settle_seeds < 1:
        raise CliError(f'--settle-seeds must be at least 1, got {args.settle_seeds}')
    if args.curve_distil_to < 0:
        raise CliError(f'--curve-distil-to must be 0 or more samples, got {args.curve_distil_to}')
    if args.curve_seeds < 1:
        raise CliError(f'--curve-seeds must be at least 1, got {args.curve_seeds}')
    threads = set_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    human_dir = Path(args.human_dir)
    humans = [human_dir / name for name in HUMAN_TAKES]
    missing = [h for h in humans if not h.is_file()]
    if missing:
        raise CliError(f'{missing[0]}: human take not found (pass --human-dir DIR)')
    timings: dict[str, float] = {}

    robot = robot_from_args(args)
    bag = out / 'collection'
    start = time.perf_counter()
    resume = bag.exists()
    if resume and bag_custom_data(bag).get('samples_requested') != str(args.samples):
        raise CliError(f'{bag}: holds a collection of another size; remove it or use another --out')
    backend = face_from_args(args, robot)
    with tqdm(total=args.samples, desc='collect', unit='sample', file=sys.stderr,
              disable=args.quiet) as bar:
        collect(backend, robot, bag, args.samples, seed=args.collect_seed, resume=resume,
                face_spec=args.face, progress=bar.update, settle=args.settle,
                settle_time=args.settle_time)
    # A reused bag (an earlier demo's, resumed) took no collection time here: say so.
    timings['collect (bag reused)' if resume else 'collect'] = time.perf_counter() - start

    start = time.perf_counter()
    model_path = out / 'model.pt'
    bundle = train_from_args(args, [str(bag)], quiet=args.quiet)
    save_model(model_path, bundle)
    timings['train'] = time.perf_counter() - start
    print_training_summary(bundle, model_path)
    if args.amortized_steps > 0:
        # The one-pass network (paper, V-B's wish), trained through the frozen surrogate.
        start = time.perf_counter()
        amortize_collection(bundle, load_collections([bag]), int(bundle.metadata['training']['split_seed']),
                            steps=args.amortized_steps, seed=args.collect_seed)
        save_model(model_path, bundle)
        timings['train amortized'] = time.perf_counter() - start

    start = time.perf_counter()
    retargeter = load_retargeter(model_path, robot=robot)
    split = model_split(retargeter, load_collections([bag]), seed=args.seed)
    # A fresh face for the evaluation: same face, its own camera-noise sequence.
    eval_backend = settled_face_from_args(args, robot)
    plots = Path(args.plots)
    run = run_evaluation(args, retargeter, split, eval_backend, robot_split=True,
                         humans=[str(h) for h in humans], plots_dir=plots, face_label=args.face)
    # Fig. 5's counterpart: faces of each human take, person beside ours and the best baseline.
    faces = human_take_faces(humans, run.results[-len(humans):], split.context, eval_backend,
                             plots, samples=args.human_samples)
    timings['evaluate'] = time.perf_counter() - start
    settle_section, settle_json = 'Not run (--no-settle-study).', dict[str, object]()
    if not args.no_settle_study:
        start = time.perf_counter()
        settle_section, settle_json = settle_study(args, robot, bag, model_path,
                                                   [str(h) for h in humans])
        timings['settle study'] = time.perf_counter() - start

    calibration_section, calibration_json = 'Not run (--no-calibration-study).', dict[str, object]()
    if not args.no_calibration_study:
        start = time.perf_counter()
        takes = [read_livelink_csv(h) for h in humans] + (
            [recording_from_capture(LIVELINK_CAPTURE)] if LIVELINK_CAPTURE.is_file() else [])
        calibration_section, calibration_json = calibration_study(
            build_methods(split.context, ['surrogate_adam']), takes, eval_backend, robot,
            split.robot_default, split.weights, samples=args.human_samples,
            block_seconds=args.block_seconds)
        timings['calibration study'] = time.perf_counter() - start

    start, grids = time.perf_counter(), training_grids(args)
    paper_section, paper_json = paper_side_by_side(
        PAPER_TEXT, robot, out, run.results, samples=args.hard_face_samples,
        configs=grids[0], inverse_configs=grids[1],
        seed=args.collect_seed, split_seed=args.split_seed, face_seed=args.face_seed,
        test_limit=args.test_limit, workers=args.workers,
        progress=None if args.quiet else lambda m: print(f'  ... {m}', file=sys.stderr))
    timings['paper side by side (hard face)'] = time.perf_counter() - start

    curves_section, curves_data = 'Not run (--curve-sizes 0).', dict[str, object]()
    if args.curve_sizes != [0]:
        # Issue 12: accuracy against samples and robot hours, random and active collection.
        start = time.perf_counter()
        spec = CurveSpec(sizes=args.curve_sizes, prior=humans[0], human=humans[1],
                         collect_seed=args.collect_seed, configs=grid_configs(args.curve_grid),
                         baseline_configs=grid_configs(args.curve_grid, inverse=True),
                         human_samples=args.human_samples, block_seconds=args.block_seconds,
                         distil_to=args.curve_distil_to, teachers=args.teachers,
                         distil_rounds=args.distil_rounds, training_seeds=args.curve_seeds,
                         workers=args.workers,
                         active=ActiveSettings(threads=threads))   # --threads: see set_threads
        say = (lambda line: None) if args.quiet else (lambda line: print(line, file=sys.stderr))
        curves = run_curves(spec, robot, lambda: face_from_args(args, robot), eval_backend,
                            out / 'curves', say)
        curves_section = curves_markdown(curves, plot_curves(curves, plots / 'learning_curves.png'),
                                         Path(args.report).resolve().parent)
        curves_data = curves_json(curves)
        timings['learning curves'] = time.perf_counter() - start

    t = bundle.metadata['training']
    solver = bundle.metadata['solver']
    provenance = {
        'command': f'face-retarget {" ".join(sys.argv[1:])}' if sys.argv[1:2] == ['demo']
        else f'face-retarget demo --out {args.out}',
        **machine_info(),
        'torch': f'{torch.__version__}, {threads} thread(s), device {t["device"]}',
        'robot': f'{robot.name} ({robot.num_actuators} actuators, {robot.fingerprint()}), '
                 f'face {args.face!r} (face seed {args.face_seed})',
        'data': f'{args.samples} samples (collection seed {args.collect_seed}), split '
                f'{"/".join(map(str, t["split_sizes"]))} train/val/test (split seed {t["split_seed"]})',
        'surrogate': f'{t["best"]["config"]["hidden"]} hidden x {t["best"]["config"]["depth"]} '
                     f'residual layers, lr {t["best"]["config"]["lr"]:g}, batch '
                     f'{t["best"]["config"]["batch"]} (grid {args.grid!r}, '
                     f'{len(t["grid"])} configs), validation loss {t["best"]["val_loss"]:.6f}',
        'solver default': f'start {solver["init"]!r}, {solver["steps"]} Adam steps, lr '
                          f'{solver["lr"]}, projection {solver["projection"]!r}, skin refine '
                          f'{solver.get("skin_refine", 0.0):g}',
        'wall time': ', '.join(f'{k} {v:.0f} s' for k, v in timings.items()),
    }
    notes = (
        'BD: sum over the robot\'s blendshapes of |reading - target|, the reading being the '
        'face\'s calibrated response to the method\'s commands (closed loop). wBD weights '
        'blendshape i by mean(sigma) / sigma_i, sigma from the training targets, sigma_i '
        f'floored at {SIGMA_FLOOR_FRACTION:g} x mean(sigma) so that shapes no actuator moves '
        '(camera noise only) cannot dominate. ± is the 95% confidence interval: 1.96 s / '
        'sqrt(n) over independent robot test targets; over a human take\'s frames, which are '
        'correlated in time (60 Hz video), a circular block bootstrap over time (blocks of '
        f'{args.block_seconds:g} s; each table names its method and sample count). '
        'ms / target is the batch solve time divided by the number of targets on the '
        'machine above (not a single-target latency). Human targets: each take calibrated on '
        'its first second (10 frames at 0.1 s), targets = frames - neutral clipped to [0, 1], '
        f'{args.human_samples} frames evenly subsampled after the calibration second.'
    )
    grid_rows = ['| config | validation loss | best epoch / epochs | stopped by | seconds |',
                 '| --- | --- | --- | --- | --- |']
    for row in t['grid']:
        c = row['config']
        grid_rows.append(f"| h{c['hidden']} d{c['depth']} lr{c['lr']:g} b{c['batch']} "
                         f"| {row['val_loss']:.6f} | {row['best_epoch']} / {row['epochs']} "
                         f"| {row.get('stopped', '')} | {row['seconds']} |")
    if 'inverse_nn' in bundle.metadata:
        inv = bundle.metadata['inverse_nn']
        c = inv['config']
        grid_rows.append(f"| inverse NN h{c['hidden']} d{c['depth']} lr{c['lr']:g} b{c['batch']} "
                         f"| {inv['val_loss']:.6f} | {inv['best_epoch']} / {inv['epochs']} "
                         f"| {inv.get('stopped', '')} | {inv['seconds']} |")
    searched = t.get('grid_searched') or {}
    training = (f'Smooth L1 (delta 1), Adam, lr x0.1 after 40 epochs without a 1% validation '
                f'improvement, early stopping after 60, at most {args.max_epochs} epochs (a cap: '
                f'early stopping decides); grid {args.grid!r} searched: '
                f'{searched.get("axes", "?")}, up to {t.get("workers", 1)} configurations at a time in '
                f'parallel processes; surrogate validation MAE per blendshape '
                f'{t["val_mae"]:.4f}.\n\n' + '\n'.join(grid_rows))
    sections = [('How to read this', notes), *run.sections(),
                ('Settling: robot time and accuracy (auto and predict against settled readings)',
                 settle_section),
                ('Automatic calibration against the button (paper V-B)', calibration_section),
                ('The paper side by side: ratios, and Table I on a hard face', paper_section),
                ('Learning curves: samples, robot hours, random and active collection',
                 curves_section),
                ('Acceptance checks (computed)', acceptance_markdown(run.results)),
                ('Training', training),
                ('Faces (Fig. 5)', faces_section(faces, Path(args.report).resolve().parent))]
    unseen = linked_reports(plots / 'unseen', Path(args.report).parent, 'make unseen')
    sections += [('Unseen faces', unseen)] if unseen else []
    if run.plots:
        report_dir = Path(args.report).resolve().parent
        links = '\n'.join(f'![{p.stem}]({os.path.relpath(p.resolve(), report_dir)})'
                          for p in run.plots)
        sections.append(('Plots', links))
    write_markdown(args.report, 'Evaluation: face_retarget on the virtual face', provenance, sections)
    (out / 'evaluation.json').write_text(json.dumps(
        run.to_json() | {'settle_study': settle_json, 'calibration_study': calibration_json,
                         'paper_side_by_side': paper_json,
                         'learning_curves': curves_data},
        indent=2))
    print(f'\n{args.report}: report written ({", ".join(str(p) for p in run.plots)}); '
          f'results as JSON in {out / "evaluation.json"}')
    print('wall time: ' + provenance['wall time'])
    print(f'faces: {", ".join(str(f.path) for f in faces)}\nlive view: with the graph running '
          f'(docs/NODES.md), `face_view --ros-args -r __ns:=/face -p model:={model_path}`, then '
          'open http://127.0.0.1:8080/ in a browser')
    return 0


def register(subparsers: Subparsers) -> None:
    """Add `demo`."""
    p = subparsers.add_parser(
        'demo', help='collect, train and evaluate on the virtual face; writes EVALUATION.md')
    add_face_arguments(p)
    p.add_argument('--out', required=True, metavar='DIR', help='folder for the bag and model')
    p.add_argument('--samples', type=int, default=20000, help='samples to collect (default 20000)')
    p.add_argument('--collect-seed', type=int, default=0, help='sampling seed of the collection')
    p.add_argument('--amortized-steps', type=int, default=20000,
                   help='training steps of the one-pass amortized network (0: none; default 20000)')
    p.add_argument('--human-dir', default=str(DEFAULT_HUMAN_DIR), metavar='DIR',
                   help=f'folder with {" and ".join(HUMAN_TAKES)} (default {DEFAULT_HUMAN_DIR})')
    p.add_argument('--report', default='EVALUATION.md', metavar='PATH',
                   help='Markdown report to write (default EVALUATION.md)')
    p.add_argument('--plots', default='evaluation', metavar='DIR',
                   help='folder for the PNG plots (default evaluation/)')
    add_settle_arguments(p)
    p.add_argument('--no-settle-study', action='store_true',
                   help='skip comparing the auto-settled (and a predicted) collection with settled readings')
    p.add_argument('--settle-seeds', type=int, default=4, metavar='K',
                   help='settle study: models per kind of reading, one per initial-weights '
                        'seed, averaged (default 4; the second pair shows the training noise)')
    p.add_argument('--hard-face-samples', type=int, default=10000, metavar='N',
                   help="samples of the hard face's Table I (face.hard; 0: skip it; default 10000)")
    p.add_argument('--no-calibration-study', action='store_true',
                   help='skip comparing automatic calibration with the button on the takes')
    p.add_argument('--curve-sizes', type=int, nargs='+', default=list(DEFAULT_SIZES), metavar='N',
                   help='learning-curve sizes, random and active (default '
                        f'{" ".join(map(str, DEFAULT_SIZES))}; 0: no curves)')
    p.add_argument('--curve-grid', default='fast', choices=sorted(GRIDS),
                   help="training grid of every learning-curve model (default fast: small's "
                        'faster config alone)')
    p.add_argument('--curve-distil-to', type=int, default=DEFAULT_CURVE_DISTIL_TO, metavar='N',
                   help='a learning-curve model of n < N samples also learns from N - n '
                        'pseudo-samples of an additive teacher (default '
                        f'{DEFAULT_CURVE_DISTIL_TO}; 0: the paper\'s training for all)')
    p.add_argument('--curve-seeds', type=int, default=DEFAULT_TRAINING_SEEDS, metavar='K',
                   help='learning-curve models per point, each split and initialised from its '
                        'own training seed; points and goals are their mean (default '
                        f'{DEFAULT_TRAINING_SEEDS}; each seed costs the curves\' training again)')
    add_training_arguments(p)
    add_evaluation_arguments(p)
    add_common_arguments(p)
    p.set_defaults(func=cmd_demo, compare_solvers=True, steps_sweep=True, lr_sweep=True)
