"""`face-retarget`: the command-line tool, one module per group of subcommands.

Each module in SUBCOMMAND_MODULES has ``register(subparsers)``, which adds its subcommands
and sets ``func`` on them. The tool only parses arguments and calls the packages below it.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from face_retarget.cli.common import run_guarded

__all__ = ['SUBCOMMAND_MODULES', 'build_parser', 'main']

SUBCOMMAND_MODULES = (
    'face_retarget.cli.collect',
    'face_retarget.cli.reliability',
    'face_retarget.cli.train',
    'face_retarget.cli.evaluate',
    'face_retarget.cli.demo',
    'face_retarget.cli.stream',
    'face_retarget.cli.amortized',
    'face_retarget.cli.bench',
)


def build_parser() -> argparse.ArgumentParser:
    """The `face-retarget` parser with every module's subcommands."""
    parser = argparse.ArgumentParser(
        prog='face-retarget',
        description='Retarget human facial expressions (ARKit blendshapes) to a robot face.',
    )
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run `face-retarget ARGV`; the exit status (2 for a user error)."""
    args = build_parser().parse_args(argv)
    return run_guarded(args.func, args)


if __name__ == '__main__':
    sys.exit(main())
