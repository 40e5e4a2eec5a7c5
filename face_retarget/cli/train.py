"""`train`: fit the surrogate (grid search) and the inverse-network baseline into a model file."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch
from tqdm import tqdm

from face_retarget.cli.common import CliError, Subparsers, register_user_error
from face_retarget.data.dataset import PAPER_SPLIT, check_split_ratios, load_collections
from face_retarget.method.distillation import DEFAULT_DISTIL_ROUNDS, DEFAULT_TEACHERS
from face_retarget.method.model import ModelBundle, ModelFileError, save_model
from face_retarget.method.solver.settings import (
    INIT_STRATEGIES,
    PROJECTIONS,
    SolverSettings,
    default_solver_settings,
)
from face_retarget.method.solver.tuning import LR_CANDIDATES
from face_retarget.method.training import (
    GRIDS,
    TrainConfig,
    choose_solver_lr,
    describe_grid,
    fit_model,
    grid_configs,
)

register_user_error(ModelFileError)


def set_threads(threads: int) -> int:
    """Torch intra-op threads (default 1).

    The surrogate's matrices are small (batches of a few hundred, 256 wide): on an idle 2-core
    machine a second thread gained ~10% per training epoch (0.54 vs 0.60 s), while on a shared
    machine a 2-thread training ran at 20-40 s per epoch, its threads waiting for each other.
    """
    torch.set_num_threads(max(1, threads))
    return torch.get_num_threads()


def resolve_device(device: str) -> str:
    """The torch device to train on; CliError for one this machine lacks."""
    if device.startswith('cuda') and not torch.cuda.is_available():
        raise CliError(f'--device {device}: CUDA is not available on this machine')
    if device != 'cpu' and not device.startswith('cuda'):
        raise CliError(f"--device {device!r}: expected 'cpu' or 'cuda[:N]'")
    return device


def add_common_arguments(p: argparse.ArgumentParser) -> None:
    """Add --threads and --quiet."""
    p.add_argument('--threads', type=int, default=1,
                   help='torch CPU threads (default 1: small matrices; more threads only help '
                        'on an otherwise idle machine)')
    p.add_argument('--quiet', action='store_true', help='no progress bars or progress lines')


def add_training_arguments(p: argparse.ArgumentParser) -> None:
    """Add the training options `train` and `demo` share."""
    p.add_argument('--grid', default='small', choices=sorted(GRIDS),
                   help='surrogate hyper-parameter grid over hidden x depth x lr x batch '
                        f'(default small: {len(GRIDS["small"])} configs; medium: '
                        f'{len(GRIDS["medium"])}; wide: {len(GRIDS["wide"])})')
    p.add_argument('--inverse-grid', default='small', choices=[*sorted(GRIDS), 'none'],
                   help="grid for the inverse-network baseline ('none' skips it)")
    p.add_argument('--max-epochs', type=int, default=TrainConfig.max_epochs,
                   help=f'epochs per config at most (default {TrainConfig.max_epochs})')
    p.add_argument('--split-seed', type=int, default=0, help='train/val/test split seed')
    p.add_argument('--init-seed', type=int, default=None,
                   help='seed of the initial weights and batch order (default: the split seed)')
    p.add_argument('--workers', type=int, default=2, metavar='N',
                   help='processes training grid configurations in parallel, one thread each '
                        '(default 2: the machine\'s cores; 1: one after another, per-epoch progress)')
    p.add_argument('--device', default='cpu', help="'cpu' (default) or 'cuda'")
    p.add_argument('--distil', type=int, default=0, metavar='N',
                   help='also train the surrogate on N skin-safe random commands labelled by an '
                        'additive teacher (per-actuator prior; for small collections, '
                        'method.distillation); default 0: the paper\'s training')
    p.add_argument('--teachers', type=int, default=DEFAULT_TEACHERS, metavar='K',
                   help='distillation (--distil, and the demo\'s learning curves): the mean of K '
                        f'additive teachers labels the pseudo-samples (default {DEFAULT_TEACHERS})')
    p.add_argument('--distil-rounds', type=int, default=DEFAULT_DISTIL_ROUNDS, metavar='R',
                   help='distillation: up to R born-again rounds after the first student (the '
                        'kept student relabels the pseudo-samples for a fresh one, kept while '
                        f'the validation loss falls; default {DEFAULT_DISTIL_ROUNDS}, 0: none)')
    p.add_argument('--solver-init', choices=INIT_STRATEGIES, default=None,
                   help=f"start strategy recorded in the model (default {default_solver_settings()['init']})")
    p.add_argument('--solver-projection', choices=PROJECTIONS, default=None,
                   help='projection recorded in the model (default '
                        f"{default_solver_settings()['projection']})")
    p.add_argument('--solver-steps', type=int, default=None, help='Adam steps (default 200)')
    p.add_argument('--solver-lr', type=_lr_option, default='auto', metavar='LR|auto',
                   help="Adam learning rate recorded in the model (default auto: of "
                        f"{', '.join(f'{lr:g}' for lr in LR_CANDIDATES)}, the one whose "
                        'commands come closest by the surrogate distance on the validation '
                        'split)')
    p.add_argument('--solver-skin-refine', type=float, default=None, metavar='F',
                   help='fraction of the steps spent with each pair\'s smaller side held at min '
                        f"(default {default_solver_settings()['skin_refine']})")


def _lr_option(text: str) -> float | str:
    if text == 'auto':
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") from None


def solver_from_args(args: argparse.Namespace) -> SolverSettings:
    """The solver defaults to record: the package's, overridden by the --solver-* options."""
    solver = default_solver_settings()
    if args.solver_init is not None:
        solver['init'] = args.solver_init
    if args.solver_projection is not None:
        solver['projection'] = args.solver_projection
    if args.solver_steps is not None:
        solver['steps'] = args.solver_steps
    if isinstance(args.solver_lr, float):
        solver['lr'] = args.solver_lr
    if args.solver_skin_refine is not None:
        solver['skin_refine'] = args.solver_skin_refine
    if solver['steps'] < 0 or solver['lr'] <= 0 or not 0 <= solver['skin_refine'] <= 1:
        raise CliError('--solver-steps must be >= 0, --solver-lr > 0, --solver-skin-refine in [0, 1]')
    return solver


def training_grids(args: argparse.Namespace) -> tuple[list[TrainConfig], list[TrainConfig]]:
    """The surrogate's and the inverse network's grids the options ask for."""
    base = replace(TrainConfig(), max_epochs=args.max_epochs)
    inverse = [] if args.inverse_grid == 'none' else grid_configs(args.inverse_grid, base, inverse=True)
    return grid_configs(args.grid, base), inverse


def check_training_arguments(args: argparse.Namespace) -> None:
    """CliError for training options no training can use (`demo` asks before it collects)."""
    if args.max_epochs < 1 or args.workers < 1:
        raise CliError('--max-epochs and --workers must be at least 1')
    if args.distil < 0:
        raise CliError(f'--distil must be 0 or more pseudo-samples, got {args.distil}')
    if args.teachers < 1:
        raise CliError(f'--teachers must be at least 1, got {args.teachers}')
    if args.distil_rounds < 0:
        raise CliError(f'--distil-rounds must be 0 or more, got {args.distil_rounds}')


def _split_option(text: str) -> tuple[float, float, float]:
    """`--split TRAIN:VAL:TEST` as three ratios (the rule is `check_split_ratios`)."""
    parts = text.split(':')
    try:
        if len(parts) != 3:
            raise ValueError
        numbers = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'expected three ratios TRAIN:VAL:TEST such as 8:1:1 or 9:1:0, got {text!r}') from None
    try:
        return check_split_ratios(numbers)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text!r}: training and validation ratios must be above 0, the test ratio 0 or more'
        ) from None


def train_from_args(args: argparse.Namespace, bags: list[str], quiet: bool = False) -> ModelBundle:
    """Shared by `train` and `demo`: load bags, grid-search, return the bundle."""
    check_training_arguments(args)
    device = resolve_device(args.device)
    data = load_collections(bags)
    if len(data) < 30:
        raise CliError(f'{len(data)} samples is too few to train on (need at least 30)')
    configs, inverse = training_grids(args)
    workers = 1 if device != 'cpu' else args.workers
    # In parallel each configuration reports once, when it is done: count configurations.
    per_config = 1 if workers > 1 else args.max_epochs
    bar = tqdm(total=(len(configs) + len(inverse)) * per_config, desc='train',
               unit='config' if workers > 1 else 'epoch', file=sys.stderr, disable=quiet)
    wrapped_state: dict[str, int | None] = {'last': None}

    def tracked(label: str, epoch: int, max_epochs: int, val: float) -> None:
        # a new config starts at epoch 1: credit the skipped epochs of the previous one
        last = wrapped_state['last']
        if workers == 1 and epoch == 1 and last is not None:
            bar.update(max_epochs - last)
        wrapped_state['last'] = epoch
        bar.update(1)
        bar.set_postfix_str(f'{label} val {val:.5f}')

    start = time.perf_counter()
    # `demo` has no --split: its Table I scores the model on its own test split.
    bundle = fit_model(data, configs, inverse, seed=args.split_seed, init_seed=args.init_seed,
                       device=device, solver=solver_from_args(args), progress=tracked,
                       workers=workers, distil=args.distil, teachers=args.teachers,
                       distil_rounds=args.distil_rounds,
                       split_ratios=getattr(args, 'split', PAPER_SPLIT))
    bar.close()
    bundle.metadata['training']['seconds'] = round(time.perf_counter() - start, 1)
    bundle.metadata['training']['threads'] = torch.get_num_threads()
    bundle.metadata['training']['workers'] = workers
    bundle.metadata['training']['grid_searched'] = {
        'name': args.grid, 'axes': describe_grid(args.grid), 'configs': len(configs)}
    bundle.metadata['training']['device'] = device
    if args.solver_lr == 'auto':
        choice = choose_solver_lr(bundle, data, args.split_seed)
        if not quiet:
            print(f'solver learning rate: {choice.describe()}', file=sys.stderr)
    return bundle


def print_training_summary(bundle: ModelBundle, out: Path) -> None:
    """Print the grid with the chosen surrogate marked, its validation error, the baseline and
    the recorded solver defaults."""
    t = bundle.metadata['training']
    print(f'{out}: surrogate for robot {bundle.robot.name!r}, {t["split_sizes"]} train/val/test, '
          f'{t["seconds"]} s on {t["threads"]} thread(s)')
    for row in t['grid']:
        c = row['config']
        mark = '*' if row['config'] == t['best']['config'] else ' '
        print(f"  {mark} h{c['hidden']} d{c['depth']} lr{c['lr']:g} b{c['batch']}: val loss "
              f"{row['val_loss']:.6f} (best epoch {row['best_epoch']}/{row['epochs']}, "
              f"{row.get('stopped', '')}, {row['seconds']} s)")
    print(f"  surrogate validation MAE per blendshape: {t['val_mae']:.4f}")
    for dead in t.get('dead_outputs', []):
        print(f"  dead output {dead['name']} (predicted {dead['level']:g} on every training "
              f"sample): refit, validation MAE {dead['val_mae_dead']:.4f} -> "
              f"{dead['val_mae_refit']:.4f}, {'kept' if dead['kept'] else 'not kept'}")
    if 'distillation' in t:
        d = t['distillation']
        student = d['student_val_loss']
        print(f"  distillation, {d['pseudo_samples']} pseudo-samples of {d.get('teachers', 1)} additive "
              "teacher(s): "
              f"kept {d['kept']} (val loss teacher {d['teacher']['val_loss']:.6f}, plain "
              f"{d['plain_val_loss']:.6f}, distilled "
              f"{'not trained' if student is None else f'{student:.6f}'}; {d['seconds']} s)")
        if d.get('round_val_losses'):
            losses = ', '.join(f'{v:.6f}' for v in d['round_val_losses'])
            print(f"  born-again rounds: {d['rounds_kept']} of {d['rounds']} kept (val loss "
                  f"{losses}; {d.get('rounds_seconds', '?')} s)")
    if 'inverse_nn' in bundle.metadata:
        inv = bundle.metadata['inverse_nn']
        print(f"  inverse network: val loss {inv['val_loss']:.6f} ({inv['epochs']} epochs)")
    print(f"  solver: {bundle.metadata['solver']}")


def cmd_train(args: argparse.Namespace) -> int:
    """`train`: the surrogate (and inverse baseline) from collection bags, into a model file."""
    out = Path(args.out)
    if out.exists() and not args.force:
        raise CliError(f'{out}: already exists (use --force to replace it)')
    if not out.parent.is_dir():
        raise CliError(f'{out.parent}: no such folder')
    set_threads(args.threads)
    bundle = train_from_args(args, args.bags, quiet=args.quiet)
    save_model(out, bundle)
    print_training_summary(bundle, out)
    return 0


def register(subparsers: Subparsers) -> None:
    """Add `train`."""
    p = subparsers.add_parser('train', help='train the surrogate (and inverse baseline) from bags')
    p.add_argument('bags', nargs='+', metavar='BAG', help='collection bag(s) of one robot')
    p.add_argument('--out', required=True, metavar='MODEL', help='model file to write')
    add_training_arguments(p)
    add_common_arguments(p)
    p.add_argument('--split', type=_split_option, default=PAPER_SPLIT, metavar='TRAIN:VAL:TEST',
                   help="ratios of the collection's split (default 8:1:1, the paper's; 9:1:0 "
                        'trains on every sample but a validation tenth, for a model scored only '
                        'on another collection with `evaluate --targets`)')
    p.add_argument('--force', action='store_true', help='replace --out if it exists')
    p.set_defaults(func=cmd_train)
