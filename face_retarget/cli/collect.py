"""`collect`, `import-csv` and `bag-info`: getting data into rosbag2 bags and looking at it."""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
from pathlib import Path

from tqdm import tqdm

from face_retarget.cli.common import (
    CliError,
    Subparsers,
    add_face_arguments,
    add_settle_arguments,
    face_from_args,
    robot_from_args,
    settle_summary,
)
from face_retarget.data.bagio import (
    BagError,
    bag_custom_data,
    bag_topics,
    encode_multiarray,
    read_metadata,
    write_bag,
)
from face_retarget.data.collection import RAW_TOPIC, CommandSampler, collect
from face_retarget.data.dataset import load_collection_bag
from face_retarget.data.livelink import read_livelink_csv
from face_retarget.face.robot import RobotDescription
from face_retarget.sampling import STRATEGIES, ActiveSettings, make_sampler

ACTIVE_DEFAULTS = ActiveSettings()


def sampler_from_args(args: argparse.Namespace, robot: RobotDescription) -> CommandSampler:
    """The --strategy's sampler; its round lines go to the progress output."""
    settings = ActiveSettings(
        first_round=args.first_round, round_size=args.round_size,
        random_share=args.random_share, prior_share=args.prior_share,
        disagreement_share=args.disagreement_share, committee=args.committee, pool=args.pool,
        noise=args.noise, epochs=args.round_epochs, threads=args.round_threads)
    return make_sampler(args.strategy, robot, args.seed, args.samples, priors=args.prior or (),
                        settings=settings,
                        progress=lambda line: tqdm.write(line, file=sys.stderr))


def add_strategy_arguments(p: argparse.ArgumentParser) -> None:
    """--strategy, --prior and the active strategy's settings."""
    d = ACTIVE_DEFAULTS
    p.add_argument('--strategy', choices=STRATEGIES, default='random',
                   help='random: the paper\'s uniform commands (default); active: rounds, each '
                        'chosen by a surrogate trained on what came before')
    p.add_argument('--prior', action='append', metavar='CSV',
                   help='active: a Live Link Face take of the faces retargeting will be asked for '
                        '(repeatable; alex_rom_3.csv, never the held-out alex_rom_4.csv)')
    p.add_argument('--first-round', type=int, default=d.first_round, metavar='N',
                   help=f'active: random samples before the first surrogate (default {d.first_round})')
    p.add_argument('--round-size', type=int, default=d.round_size, metavar='N',
                   help=f'active: samples per later round (default {d.round_size})')
    p.add_argument('--random-share', type=float, default=d.random_share, metavar='F',
                   help=f'active: share of each round drawn at random (default {d.random_share:g})')
    p.add_argument('--prior-share', type=float, default=d.prior_share, metavar='F',
                   help='active: share solved for the prior\'s faces, with noise (default '
                        f'{d.prior_share:g}; drawn at random without --prior); the rest of a '
                        'round goes near the worst-predicted samples')
    p.add_argument('--disagreement-share', type=float, default=d.disagreement_share, metavar='F',
                   help='active: share drawn where a committee of surrogates disagrees most '
                        f'(default {d.disagreement_share:g}: it did not beat random on the '
                        'virtual face, see sampling.active)')
    p.add_argument('--committee', type=int, default=d.committee, metavar='N',
                   help=f'active: members of that committee (default {d.committee})')
    p.add_argument('--pool', type=int, default=d.pool, metavar='N',
                   help='active: random candidates the committee weighs per command it chooses '
                        f'(default {d.pool})')
    p.add_argument('--noise', type=float, default=d.noise, metavar='STD',
                   help=f'active: exploration noise in normalised units (default {d.noise:g})')
    p.add_argument('--round-epochs', type=int, default=d.epochs, metavar='N',
                   help=f'active: epochs per warm-started round (default {d.epochs})')
    p.add_argument('--round-threads', type=int, default=d.threads, metavar='N',
                   help=f'active: torch threads while a round trains (default {d.threads})')


def strategy_summary(path: Path) -> str:
    """The bag's strategy, settings and rounds with their training times."""
    meta = bag_custom_data(path)
    strategy = meta.get('strategy', 'random')
    if strategy == 'random':
        return '  strategy random (uniform commands, one side of each antagonistic pair zeroed)'
    rounds = json.loads(meta.get('strategy_rounds') or '[]')
    lines = [f'  strategy {strategy}, prior {meta.get("strategy_prior")}, settings '
             f'{meta.get("strategy_settings")}',
             f'  {len(rounds)} trained rounds, {meta.get("strategy_train_seconds", "0")} s of '
             'training in all:']
    lines += [f'    round {r["round"]} at sample {r["start"]}: trained {r["train_seconds"]} s '
              f'({r["epochs"]} epochs, val loss {r["val_loss"]:.6f}); {r["random"]} random, '
              f'{r["prior"]} prior, {r["error"]} error' for r in rounds]
    return '\n'.join(lines)


def cmd_collect(args: argparse.Namespace) -> int:
    """`collect`: record a (resumable) collection bag from the face."""
    robot = robot_from_args(args)
    out = Path(args.out)
    if out.exists() and not args.resume:
        raise CliError(f'{out}: already exists; pass --resume to continue it or choose another path')
    sampler = sampler_from_args(args, robot)     # bad settings or prior: refused before the face starts
    backend = face_from_args(args, robot)
    try:
        with tqdm(total=args.samples, desc='collect', unit='sample', file=sys.stderr,
                  disable=args.quiet) as bar:
            if args.resume and out.exists():
                # a bag interrupted before its first checkpoint has no metadata: it starts from 0
                with contextlib.suppress(BagError):
                    bar.update(int(bag_custom_data(out).get('samples_committed', 0)))
            result = collect(
                backend, robot, out, args.samples, args.seed,
                resume=args.resume, checkpoint_every=args.checkpoint_every,
                face_spec=args.face, progress=bar.update, settle=args.settle,
                settle_time=args.settle_time,
                warn=lambda text: tqdm.write(f'warning: {text}', file=sys.stderr),
                sampler=sampler,
            )
    finally:
        # Also after an error: a ROS face's executor thread must not outlive the process.
        close = getattr(backend, 'close', None)
        if callable(close):
            close()
    print(f'{result.path}: {result.samples} samples ({result.new_samples} new) for robot '
          f'{robot.name!r}, seed {args.seed}, settle {result.settle}')
    summary = settle_summary(result)
    if summary:
        print(summary)
    print(strategy_summary(result.path))
    summarise_collection(result.path)
    return 0


def summarise_collection(path: Path) -> None:
    """Print what a collection bag holds: sizes, and how many blendshapes move."""
    data = load_collection_bag(path)
    targets = data.targets
    moving = targets.std(axis=0) > 0.02
    print(f'  actuators {data.robot.num_actuators}, pairs {len(data.robot.antagonistic_pairs)}, '
          f'blendshapes that move: {int(moving.sum())}/52')
    print(f'  robot default read-out: mean {data.robot_default.mean():.3f}, '
          f'max {data.robot_default.max():.3f}')
    violations = int(data.robot.violations(data.commands).sum())
    print(f'  samples breaking the skin rule or a range: {violations}')


def cmd_import_csv(args: argparse.Namespace) -> int:
    """`import-csv`: a Live Link Face CSV take as a bag of raw blendshapes."""
    recording = read_livelink_csv(args.csv)
    out = Path(args.out)
    if out.exists():
        if not args.force:
            raise CliError(f'{out}: already exists (use --force to replace it)')
        shutil.rmtree(out)
    frames = recording.blendshapes
    times = recording.times
    if args.start or args.duration:
        keep = times >= args.start
        if args.duration:
            keep &= times < args.start + args.duration
        frames, times = frames[keep], times[keep] - args.start
    if frames.shape[0] == 0:
        raise CliError(f'{args.csv}: no frames in the selected time range')
    base_ns = int(args.base_time * 1e9)
    write_bag(
        out,
        ((RAW_TOPIC, base_ns + round(t * 1e9), encode_multiarray(f, 'blendshapes'))
         for t, f in zip(times, frames)),
        custom_data={'source': Path(args.csv).name, 'format': 'live link face csv'},
    )
    print(f'{out}: {frames.shape[0]} frames on {RAW_TOPIC}, {times[-1]:.2f} s')
    return 0


def cmd_bag_info(args: argparse.Namespace) -> int:
    """`bag-info`: a bag's files, duration, topics with counts, and its custom data."""
    path = Path(args.bag)
    meta = read_metadata(path)
    duration = meta['duration']['nanoseconds'] / 1e9
    files = meta["relative_file_paths"]
    print(f"Files:             {len(files)} ({files[0]} .. {files[-1]})")
    print(f'Storage id:        {meta["storage_identifier"]}   version {meta["version"]}')
    print(f'Duration:          {duration:.3f} s')
    print(f'Messages:          {meta["message_count"]}')
    for name, count in bag_topics(path).items():
        print(f'Topic:             {name} | Count: {count}')
    for key, value in (meta.get('custom_data') or {}).items():
        first = str(value).splitlines()[0] if value else ''
        more = ' ...' if '\n' in str(value) else ''
        print(f'Custom data:       {key} = {first}{more}')
    return 0


def register(subparsers: Subparsers) -> None:
    """Add `collect`, `import-csv` and `bag-info`."""
    p = subparsers.add_parser(
        'collect', help='sample random commands, read the face, record a collection bag')
    add_face_arguments(p)
    p.add_argument('--samples', type=int, default=20000, help='samples to collect (default 20000)')
    p.add_argument('--seed', type=int, default=0, help='sampling seed')
    p.add_argument('--out', required=True, metavar='BAG', help='output bag folder')
    p.add_argument('--resume', action='store_true',
                   help='continue an interrupted collection in --out (same robot and seed)')
    p.add_argument('--checkpoint-every', type=int, default=100, metavar='N',
                   help='make samples durable every N samples (default 100)')
    add_settle_arguments(p)
    add_strategy_arguments(p)
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_collect)

    p = subparsers.add_parser(
        'import-csv', help='turn a Live Link Face CSV export into a bag on blendshapes/raw')
    p.add_argument('csv', help='Live Link Face CSV file')
    p.add_argument('--out', required=True, metavar='BAG')
    p.add_argument('--start', type=float, default=0.0, help='first second to keep')
    p.add_argument('--duration', type=float, default=0.0, help='seconds to keep (0: all)')
    p.add_argument('--base-time', type=float, default=1.7e9,
                   help='bag time of the first frame, seconds since the epoch')
    p.add_argument('--force', action='store_true', help='replace --out if it exists')
    p.set_defaults(func=cmd_import_csv)

    p = subparsers.add_parser('bag-info', help='what a bag holds (like `ros2 bag info`)')
    p.add_argument('bag')
    p.set_defaults(func=cmd_bag_info)

