"""`train-amortized`: add the one-pass inverse network to an existing model file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from face_retarget.cli.common import CliError, Subparsers
from face_retarget.data.dataset import load_collections
from face_retarget.face.robot import load_robot
from face_retarget.method.amortized import has_amortized
from face_retarget.method.amortized_training import amortize_collection, surrogate_split
from face_retarget.method.model import load_model, save_model
from face_retarget.method.solver.objective import surrogate_distance


def cmd_train_amortized(args: argparse.Namespace) -> int:
    """`train-amortized`: train the inverse network through the model's surrogate and store it."""
    robot = load_robot(args.robot) if args.robot else None
    bundle = load_model(args.model, robot=robot)
    if has_amortized(bundle) and not args.replace:
        raise CliError(f'{args.model}: already has an amortized network (pass --replace to retrain it)')
    data = load_collections(args.bags)
    # The surrogate's own split (recorded under metadata['training']): training on any other
    # would put its test targets into the network's training set.
    recorded = (bundle.metadata.get('training') or {}).get('split_seed', 0)
    split_seed = args.split_seed if args.split_seed is not None else int(recorded)
    if args.threads:
        torch.set_num_threads(args.threads)

    def progress(step: int, loss: float) -> None:
        if not args.quiet:
            print(f'  step {step}/{args.steps}: train distance {loss:.4f}', file=sys.stderr)

    result = amortize_collection(
        bundle, data, split_seed, steps=args.steps, batch=args.batch,
        lr=args.lr, hidden=args.hidden, depth=args.depth, activation=args.activation,
        synthetic_fraction=args.synthetic_fraction, seed=args.seed,
        eval_every=max(1, args.steps // 10), progress=progress,
    )
    train, val = surrogate_split(bundle, len(data), split_seed)
    targets = data.targets
    out = Path(args.out) if args.out else Path(args.model)
    save_model(out, bundle)
    with torch.no_grad():
        x = result.net(torch.as_tensor(np.clip(targets[val], 0, 1), dtype=torch.float32)).numpy()
    dist = surrogate_distance(bundle.surrogate, x, targets[val], bundle.robot.blendshape_mask).mean()
    print(f'{out}: amortized network {result.net.config["depth"]}x{result.net.config["hidden"]} '
          f'trained on {len(train)} targets + synthetic ({args.steps} steps); '
          f'validation surrogate distance {dist:.4f} on {len(val)} targets')
    return 0


def register(subparsers: Subparsers) -> None:
    """Add `train-amortized`."""
    p = subparsers.add_parser(
        'train-amortized',
        help='train the one-pass inverse network through the frozen surrogate; store it in the model')
    p.add_argument('--model', required=True, metavar='MODEL', help='model file to extend')
    p.add_argument('--bags', required=True, nargs='+', metavar='BAG',
                   help="collection bag(s) the surrogate was trained on (their training split is used)")
    p.add_argument('--out', metavar='MODEL', default=None,
                   help='write the extended model here (default: replace --model)')
    p.add_argument('--robot', metavar='PATH', default=None,
                   help='robot description the model must be for (default: the one in the model)')
    p.add_argument('--replace', action='store_true', help='retrain an existing amortized network')
    p.add_argument('--steps', type=int, default=20000, help='training steps (default 20000)')
    p.add_argument('--batch', type=int, default=256, help='targets per step (default 256)')
    p.add_argument('--lr', type=float, default=2e-3, help='Adam learning rate (default 0.002)')
    p.add_argument('--hidden', type=int, default=256, help='width (default 256)')
    p.add_argument('--depth', type=int, default=3, help='residual hidden layers (default 3)')
    p.add_argument('--activation', choices=('silu', 'relu', 'elu'), default='silu')
    p.add_argument('--synthetic-fraction', type=float, default=0.5,
                   help='share of each batch drawn from synthetic human-like targets (default 0.5)')
    p.add_argument('--seed', type=int, default=0, help='training seed')
    p.add_argument('--split-seed', type=int, default=None,
                   help="seed of the surrogate's split, in its recorded ratios (default: the model's "
                        "split_seed, else 0)")
    p.add_argument('--threads', type=int, default=0, help='torch CPU threads (default: torch decides)')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    p.set_defaults(func=cmd_train_amortized)
