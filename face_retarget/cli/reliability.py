"""`face-retarget reliability`: inject faults into real processes, write RELIABILITY.md."""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from face_retarget.cli.common import CliError, Subparsers
from face_retarget.evaluation.machine import machine_markdown
from face_retarget.reliability import CHECKS, load_checks, render_report, run_checks
from face_retarget.reliability.graph import soak


def cmd_reliability(args: argparse.Namespace) -> int:
    """`reliability`: run the fault-injection checks and write RELIABILITY.md."""
    load_checks()
    if args.minutes is not None:
        if args.minutes <= 0:
            raise CliError('--minutes must be positive')
        soak.set_minutes(args.minutes)
    names = args.only or list(CHECKS)
    unknown = [n for n in names if n not in CHECKS]
    if unknown:
        raise CliError(f'unknown checks {unknown}; available: {sorted(CHECKS)}')
    workdir = Path(tempfile.mkdtemp(prefix='face_retarget_reliability_'))
    try:
        results = run_checks(names, args.quick, workdir)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    for r in results:
        print(f'{r.name:28s} {"survived" if r.survived else "FAILED":9s} {r.lost}  ({r.seconds:.1f} s)')
        print(f'{"":28s} {r.what}')
    if args.out:
        command = 'face-retarget reliability' + (' --quick' if args.quick else '')
        if args.only:
            command += ' --only ' + ' '.join(args.only)
        if args.minutes is not None:
            command += f' --minutes {args.minutes:g}'
        Path(args.out).write_text(render_report(results, machine_markdown(command)) + '\n')
        print(f'wrote {args.out}')
    return 0 if all(r.survived for r in results) else 1


def register(subparsers: Subparsers) -> None:
    """Add `reliability`."""
    p = subparsers.add_parser('reliability', help='fault injection checks; writes RELIABILITY.md')
    p.add_argument('--quick', action='store_true', help='short versions of every check')
    p.add_argument('--only', nargs='+', metavar='CHECK', help='run only these checks')
    p.add_argument('--minutes', type=float, default=None,
                   help=f'length of the soak (default {soak.FULL_MINUTES:g}, '
                        f'--quick {soak.QUICK_MINUTES:g})')
    p.add_argument('--out', default='RELIABILITY.md', help="report path ('' for none)")
    p.set_defaults(func=cmd_reliability)
