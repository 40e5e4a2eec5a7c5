"""`evaluate`: closed-loop BD / wBD of every method on robot test splits and human takes."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from face_retarget.cli.common import (
    CliError,
    Subparsers,
    add_face_arguments,
    register_user_error,
    robot_from_args,
    settled_face_from_args,
)
from face_retarget.cli.train import add_common_arguments, set_threads
from face_retarget.data.dataset import load_collections
from face_retarget.data.livelink import read_take
from face_retarget.evaluation.autocal import BUTTON, CALIBRATIONS, NoNeutralError, calibrated_take
from face_retarget.evaluation.closed_loop import (
    DEFAULT_HUMAN_SAMPLES,
    EvaluationResult,
    RobotSplit,
    evaluate_methods,
    model_split,
    take_interval,
    targets_split,
)
from face_retarget.evaluation.methods import (
    DEFAULT_METHODS,
    METHODS,
    build_methods,
    default_methods,
)
from face_retarget.evaluation.metrics import DEFAULT_BLOCK_SECONDS, MIN_BLOCK_SECONDS, IntervalError
from face_retarget.evaluation.report import (
    lr_table,
    lr_verdict,
    methods_table,
    plot_methods,
    plot_per_blendshape,
    plot_steps,
    solver_table,
    steps_table,
)
from face_retarget.evaluation.studies import (
    DEFAULT_LR_SWEEP,
    DEFAULT_STEP_SWEEP,
    best_solver,
    compare_solvers,
    lr_sweep,
    steps_sweep,
)
from face_retarget.face.backend import FaceBackend
from face_retarget.face.robot import load_robot
from face_retarget.live.calibration import CalibrationError
from face_retarget.method.model import ModelFileError
from face_retarget.method.solver.retargeter import Retargeter, load_retargeter

register_user_error(ModelFileError, CalibrationError, IntervalError, NoNeutralError)


@dataclass
class EvaluationRun:
    """Everything one `evaluate` (or `demo`) measured, for printing, JSON and Markdown."""

    results: list[EvaluationResult] = field(default_factory=list)
    solver_rows: list[dict[str, Any]] = field(default_factory=list)
    solver_label: str = ''
    solver_default: dict[str, Any] | None = None
    step_rows: list[dict[str, Any]] = field(default_factory=list)
    step_label: str = ''
    lr_rows: list[dict[str, Any]] = field(default_factory=list)
    lr_label: str = ''
    lr_choice: dict[str, Any] | None = None     # how `train` chose the model's rate, if it did
    plots: list[Path] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The run as plain data for the results JSON."""
        out: dict[str, Any] = {}
        if self.results:
            out['methods'] = self.results[0].to_json()['methods']
            out['evaluations'] = [r.to_json() for r in self.results]
        if self.solver_rows:
            out['solver_comparison'] = {'targets': self.solver_label, 'rows': self.solver_rows}
        if self.step_rows:
            out['steps_sweep'] = {'targets': self.step_label, 'rows': self.step_rows}
        if self.lr_rows:
            out['lr_sweep'] = {'targets': self.lr_label, 'rows': self.lr_rows,
                               'model_choice': self.lr_choice}
        return out

    def sections(self) -> list[tuple[str, str]]:
        """(title, Markdown) sections of the report, in order."""
        out = [(r.label, f'{r.interval_note()}.\n\n{methods_table(r)}') for r in self.results]
        if self.solver_rows:
            best = best_solver(self.solver_rows)
            name = f'{best["init"]} / {best["projection"]} / skin refine {best["skin_refine"]:g}'
            default = self.solver_default or {}
            is_default = all(best[k] == default.get(k, 0.0 if k == 'skin_refine' else None)
                             for k in ('init', 'projection', 'skin_refine'))
            verdict = ('the model\'s default (marked) is this configuration' if is_default else
                       f'the model\'s default is {default.get("init")} / '
                       f'{default.get("projection")} / skin refine {default.get("skin_refine", 0)}')
            out.append(('Solver start and projection', (
                f'{self.solver_label}. Each row runs the model\'s {default.get("steps", 200)} Adam '
                'steps from the given start (rest pose as in the paper; mid-range x~ = 0; the '
                'commands of the L1-nearest training target; multi = all three in one batch, '
                'keeping per target the lowest surrogate distance), clipping to the range at the '
                'end (final, the paper) or after every step (step); with skin refine 0.5 the '
                'second half of the steps holds each antagonistic pair\'s smaller side at its '
                'min. Then rounding, clipping and the skin constraint; BD / wBD in closed loop; '
                'surrogate distance = mean |surrogate(sent commands) - target| per blendshape. '
                f'Lowest BD: **{name}**; {verdict}.\n\n'
                + solver_table(self.solver_rows, default))))
        if self.step_rows:
            out.append(('Error and time against optimisation steps (Fig. 4)',
                        f'{self.step_label}.\n\n{steps_table(self.step_rows)}'))
        if self.lr_rows:
            lr = (self.solver_default or {}).get('lr')
            out.append(('Solver learning rate', f'{self.lr_label}. '
                        f'{lr_verdict(self.lr_rows, lr, self.lr_choice)}\n\n'
                        f'{lr_table(self.lr_rows, lr)}'))
        return out


def print_result(result: EvaluationResult) -> None:
    """Print one evaluation's table."""
    print(f'\n{result.label} ({result.n_targets} targets)')
    print(methods_table(result))


def load_model_and_data(args: argparse.Namespace) -> tuple[Retargeter, RobotSplit]:
    """The model's Retargeter and its robot data split (from --data or its own training bags)."""
    # The face is built from the description *file* (its `<stem>_sim.yaml` makes the virtual
    # face); the model must be for that same robot.
    retargeter = load_retargeter(args.model, robot=load_robot(args.robot), device='cpu')
    training = retargeter.bundle.metadata.get('training') or {}
    bags = [args.data] if args.data else training.get('sources') or []
    if not bags:
        raise CliError(f'{args.model}: the model records no training bag; pass --data BAG')
    missing = [b for b in bags if not Path(b).exists()]
    if missing:
        raise CliError(f'training bag {missing[0]} not found (the model file names it); '
                       'pass --data BAG')
    data = load_collections(bags)
    if getattr(args, 'targets', None):
        return retargeter, targets_split(retargeter, data, load_collections([args.targets]),
                                         split_seed=args.targets_split_seed, seed=args.seed)
    split = model_split(retargeter, data, seed=args.seed)
    if not len(split.test_targets):
        raise CliError(f'{args.model}: trained with no test split of its samples (a learning-curve '
                       'model, scored on another collection): pass --targets BAG')
    return retargeter, split


def _bag_names(sources: str) -> str:
    return ', '.join(Path(s.strip()).name for s in sources.split(',')) or 'the collection'


def _subset(targets: np.ndarray, limit: int) -> np.ndarray:
    return targets if limit <= 0 or limit >= targets.shape[0] else targets[:limit]


def run_evaluation(
    args: argparse.Namespace,
    retargeter: Retargeter,
    split: RobotSplit,
    backend: FaceBackend,
    *,
    robot_split: bool,
    humans: list[str],
    plots_dir: Path | None,
    face_label: str,
) -> EvaluationRun:
    """Shared by `evaluate` and `demo`: tables, solver comparison, steps sweep and plots."""
    run = EvaluationRun()
    keys: list[str] = []        # file-name part of each result's plot
    methods = build_methods(split.context, args.methods or default_methods(retargeter.bundle))
    robot = retargeter.robot
    say = (lambda m: None) if args.quiet else (lambda m: print(f'  ... {m}', file=sys.stderr))
    if robot_split:
        n = args.test_limit
        test = _subset(split.test_targets, n)
        oracle = _subset(split.test_commands, n)
        run.results.append(evaluate_methods(
            methods, test, backend, robot, split.robot_default, split.weights,
            oracle_commands=oracle,
            label=f'Robot face ({face_label}): held-out test split of {_bag_names(split.source)}',
            progress=say))
        keys.append('robot')
        print_result(run.results[-1])
    for csv in humans:
        calibration = getattr(args, 'calibration', BUTTON)
        try:
            take = calibrated_take(read_take(csv), calibration, args.human_samples)
        except CalibrationError as exc:   # the button's: say which take, and why
            raise CalibrationError(f'{csv}: the button (the neutral of its first second) '
                                   f'refuses this take: {exc}') from None
        # A take's frames are correlated in time: its intervals come from a block bootstrap.
        interval = take_interval(take.times, args.block_seconds, Path(csv).name)
        suffix = '' if calibration == BUTTON else f', calibration {calibration}'
        run.results.append(evaluate_methods(
            methods, take.reference, backend, robot, split.robot_default, split.weights,
            label=f'Human take {Path(csv).name} on {face_label}{suffix}', progress=say,
            interval=interval, solve_targets=take.given, retargeted=take.retargeted))
        if calibration != BUTTON:
            run.results[-1].notes['calibration'] = take.describe()
        keys.append(Path(csv).stem)
        print_result(run.results[-1])
    # Solver studies use the *validation* split: the default is chosen there, not on the test.
    if args.compare_solvers:
        val = _subset(split.val_targets, args.solver_samples)
        run.solver_label = (f'{val.shape[0]} validation targets of the robot collection '
                            '(independent: 95% CI 1.96 s / sqrt(n))')
        run.solver_rows = compare_solvers(retargeter, val, backend, split.weights, progress=say)
        run.solver_default = {'init': retargeter.init, 'projection': retargeter.projection,
                              'skin_refine': retargeter.skin_refine, 'steps': retargeter.steps,
                              'lr': retargeter.lr}
        print(f'\nSolver comparison ({run.solver_label})')
        print(solver_table(run.solver_rows, run.solver_default))
    if args.steps_sweep:
        val = _subset(split.val_targets, args.solver_samples)
        run.step_label = (f'{val.shape[0]} validation targets (independent: 95% CI 1.96 s / '
                          f'sqrt(n)), start {retargeter.init!r}, projection '
                          f'{retargeter.projection!r}')
        run.step_rows = steps_sweep(retargeter, val, backend, split.weights, args.steps_list,
                                    progress=say)
        print(f'\nSteps sweep ({run.step_label})')
        print(steps_table(run.step_rows))
    if getattr(args, 'lr_sweep', False):
        val = _subset(split.val_targets, args.solver_samples)
        run.lr_label = (f'{val.shape[0]} validation targets (independent: 95% CI 1.96 s / '
                        f'sqrt(n)), the model\'s solver ({retargeter.init!r}, '
                        f'{retargeter.projection!r}, skin refine {retargeter.skin_refine:g}, '
                        f'{retargeter.steps} steps) at each learning rate')
        run.lr_rows = lr_sweep(retargeter, val, backend, split.weights, args.lr_list, progress=say)
        run.solver_default = run.solver_default or {'lr': retargeter.lr}
        run.lr_choice = (retargeter.bundle.metadata.get('training') or {}).get('solver_lr_choice')
        print(f'\nLearning-rate sweep ({run.lr_label})')
        print(lr_table(run.lr_rows, retargeter.lr))
    if plots_dir is not None and run.results:
        plots_dir.mkdir(parents=True, exist_ok=True)
        run.plots.append(plot_methods(run.results, plots_dir / 'methods_bd_wbd.png'))
        for key, result in zip(keys, run.results):
            shown = [m for m in ('linear_regression', 'inverse_nn', 'surrogate_adam', 'oracle')
                     if m in result.methods]
            run.plots.append(plot_per_blendshape(result, plots_dir / f'per_blendshape_{key}.png',
                                                 shown))
        if run.step_rows:
            run.plots.append(plot_steps(run.step_rows, plots_dir / 'steps_fig4.png',
                                        run.step_label))
    return run


def cmd_evaluate(args: argparse.Namespace) -> int:
    """`evaluate`: closed-loop BD / wBD of the method and baselines."""
    set_threads(args.threads)
    retargeter, split = load_model_and_data(args)
    backend = settled_face_from_args(args, robot_from_args(args))
    run = run_evaluation(
        args, retargeter, split, backend, robot_split=not args.human or args.robot_split,
        humans=args.human or [], plots_dir=Path(args.plots) if args.plots else None,
        face_label=args.face)
    if args.json:
        Path(args.json).write_text(json.dumps(run.to_json(), indent=2))
        print(f'\n{args.json}: results as JSON')
    if args.markdown:
        from face_retarget.evaluation.report import write_markdown

        write_markdown(args.markdown, 'Evaluation', {
            'command': 'face-retarget ' + ' '.join(sys.argv[1:]), 'model': args.model,
        }, run.sections())
        print(f'{args.markdown}: Markdown report')
    return 0


def add_evaluation_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options `evaluate` and `demo` share."""
    p.add_argument('--methods', nargs='+', default=None, metavar='NAME',
                   help=f'methods to run (default: all of {", ".join(DEFAULT_METHODS)}, and '
                        'amortized, amortized_refine when the model has that network); '
                        f'registered: {", ".join(sorted(METHODS))}')
    p.add_argument('--human-samples', type=int, default=DEFAULT_HUMAN_SAMPLES, metavar='N',
                   help=f'frames per human take, evenly subsampled (default {DEFAULT_HUMAN_SAMPLES})')
    p.add_argument('--test-limit', type=int, default=0, metavar='N',
                   help='evaluate only the first N test targets (default 0: all)')
    p.add_argument('--compare-solvers', action='store_true',
                   help='also compare start strategies x projections on validation targets')
    p.add_argument('--steps-sweep', action='store_true',
                   help="also measure error and time against optimisation steps (Fig. 4)")
    p.add_argument('--steps-list', type=int, nargs='+', default=list(DEFAULT_STEP_SWEEP),
                   metavar='K', help='step counts of the sweep')
    p.add_argument('--lr-sweep', action='store_true',
                   help="also measure the solver's closed-loop error at each --lr-list rate")
    p.add_argument('--lr-list', type=float, nargs='+', default=list(DEFAULT_LR_SWEEP),
                   metavar='LR', help='learning rates of the sweep')
    p.add_argument('--solver-samples', type=int, default=500, metavar='N',
                   help='validation targets for the solver studies (default 500)')
    p.add_argument('--seed', type=int, default=0, help='seed of the random baseline')
    p.add_argument('--calibration', choices=CALIBRATIONS, default=BUTTON,
                   help="a human take's neutral: 'button' (its first second, the paper) or "
                        "'auto' (tracked on the fly by NeutralTracker, no neutral given)")
    p.add_argument('--block-seconds', type=float, default=DEFAULT_BLOCK_SECONDS, metavar='S',
                   help='block length of the bootstrap interval over a take\'s frames (default '
                        f'{DEFAULT_BLOCK_SECONDS:g} s, at least {MIN_BLOCK_SECONDS:g})')


def check_evaluation_arguments(args: argparse.Namespace) -> None:
    """CliError for evaluation options out of range, before any work is done."""
    if args.human_samples < 1 or args.solver_samples < 1:
        raise CliError('--human-samples and --solver-samples must be at least 1')
    if args.block_seconds < MIN_BLOCK_SECONDS:
        raise CliError(f'--block-seconds must be at least {MIN_BLOCK_SECONDS:g} (a second of '
                       'video is one moment, not independent frames)')
    if any(lr <= 0 for lr in args.lr_list):
        raise CliError('--lr-list values must be > 0')
    if any(k < 0 for k in args.steps_list):
        raise CliError('--steps-list values must be >= 0')
    unknown = [m for m in args.methods or () if m not in METHODS]
    if unknown:
        raise CliError(f'unknown method {unknown[0]!r}; registered: {", ".join(sorted(METHODS))}')


def _cmd(args: argparse.Namespace) -> int:
    check_evaluation_arguments(args)
    return cmd_evaluate(args)


def register(subparsers: Subparsers) -> None:
    """Add `evaluate`."""
    p = subparsers.add_parser(
        'evaluate', help='closed-loop BD / wBD of the method and baselines (Tables I and II)')
    p.add_argument('--model', required=True, metavar='MODEL', help='model file from `train`')
    add_face_arguments(p)
    p.add_argument('--data', metavar='BAG', default=None,
                   help='collection bag the model was trained on (default: the one it records)')
    p.add_argument('--human', action='append', metavar='TAKE',
                   help='a Live Link Face take to retarget, its CSV export or a .gesichter '
                        "capture of its UDP packets (repeatable); without it the model's robot "
                        'test split is evaluated')
    p.add_argument('--targets', metavar='BAG', default=None,
                   help="score on this collection's held-out test split, calibrated with its own "
                        'robot default, whatever the model was trained on (compare models)')
    p.add_argument('--targets-split-seed', type=int, default=0, metavar='N',
                   help='split seed of --targets (default 0)')
    p.add_argument('--robot-split', action='store_true',
                   help='evaluate the robot test split as well when --human is given')
    add_evaluation_arguments(p)
    add_common_arguments(p)
    p.add_argument('--json', metavar='OUT', help='write results as JSON')
    p.add_argument('--markdown', metavar='OUT', help='write a Markdown report')
    p.add_argument('--plots', metavar='DIR', help='write PNG plots into DIR')
    p.set_defaults(func=_cmd)
