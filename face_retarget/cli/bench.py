"""`bench`: how fast retargeting is; writes BENCHMARKS.md.

The measurements live in `face_retarget.benchmarks` (solver, amortized, warm starts, the
end-to-end run through the ROS graph, the live face); this module only parses arguments and writes the report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from face_retarget.benchmarks.report import render
from face_retarget.benchmarks.run import run_bench
from face_retarget.cli.common import CliError, Subparsers


def _argv(args: argparse.Namespace) -> list[str]:
    """The command line that reproduces this run (options as parsed)."""
    argv = ['bench', '--model', str(args.model), '--device', args.device, '--out', str(args.out),
            '--threads', str(args.threads), '--seed', str(args.seed), '--face-seed', str(args.face_seed)]
    if args.robot:
        argv += ['--robot', args.robot]
    if args.sim_parameters:
        argv += ['--sim-parameters', args.sim_parameters]
    if args.human:
        argv += ['--human', *args.human]
    if args.quick:
        argv.append('--quick')
    if args.no_end_to_end:
        argv.append('--no-end-to-end')
    if args.no_live_face:
        argv.append('--no-live-face')
    return argv


def cmd_bench(args: argparse.Namespace) -> int:
    """`bench`: run the measurements and write BENCHMARKS.md."""
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    try:
        results = run_bench(args.model, _argv(args), robot=args.robot, human=args.human,
                            device=args.device, threads=args.threads, seed=args.seed,
                            face_seed=args.face_seed, quick=args.quick,
                            end_to_end=not args.no_end_to_end,
                            live_face=not args.no_live_face,
                            sim_parameters=args.sim_parameters, say=say)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    text = render(results)
    Path(args.out).write_text(text)
    print(text)
    print(f'wrote {args.out}', file=sys.stderr)
    return 0


def register(subparsers: Subparsers) -> None:
    """Add `bench`."""
    p = subparsers.add_parser(
        'bench', help='measure solver, amortized and throughput speed; write BENCHMARKS.md')
    p.add_argument('--model', required=True, metavar='MODEL', help='model file')
    p.add_argument('--device', choices=('cpu', 'cuda'), default='cpu',
                   help='cuda adds throughput rows on the GPU (CPU is always measured)')
    p.add_argument('--out', default='BENCHMARKS.md', metavar='PATH', help='report (default BENCHMARKS.md)')
    p.add_argument('--robot', metavar='PATH', default=None,
                   help="robot description of the virtual face (default: the package's nikola)")
    p.add_argument('--sim-parameters', metavar='PATH', default=None,
                   help="the moving face's sim parameters YAML (default: the robot's own); "
                        'e.g. other dynamics for the live face')
    p.add_argument('--human', nargs='*', default=[], metavar='CSV',
                   help='Live Link Face CSV takes for human BD rows')
    p.add_argument('--threads', type=int, default=1, help='torch threads (default 1)')
    p.add_argument('--seed', type=int, default=987, help='seed of the robot-like targets')
    p.add_argument('--face-seed', type=int, default=11, help='seed of the virtual face for BD')
    p.add_argument('--quick', action='store_true', help='tiny sizes (a smoke run, not a benchmark)')
    p.add_argument('--quiet', action='store_true')
    p.add_argument('--no-end-to-end', action='store_true',
                   help='skip the end-to-end measurement through the ROS graph (and the live face)')
    p.add_argument('--no-live-face', action='store_true',
                   help='skip the live face (motion to mimic, tracking, jitter per driver setting)')
    p.set_defaults(func=cmd_bench)
