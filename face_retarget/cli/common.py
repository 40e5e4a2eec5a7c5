"""Arguments and error handling shared by every `face-retarget` subcommand."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TypeAlias

from face_retarget.data.bagio import BagError
from face_retarget.data.livelink import LiveLinkFormatError
from face_retarget.face.backend import FaceBackend, FaceBackendError, resolve_face
from face_retarget.face.robot import RobotDescription, RobotDescriptionError, load_robot
from face_retarget.face.sim import SimParameterError

# Errors that are the user's input, not a bug: printed as one line, exit status 2.
USER_ERRORS: tuple[type[BaseException], ...] = (
    BagError,
    FaceBackendError,
    FileExistsError,
    FileNotFoundError,
    LiveLinkFormatError,
    RobotDescriptionError,
    SimParameterError,
    ValueError,
)


# What each subcommand module's register() adds its subcommands to (argparse's own class).
Subparsers: TypeAlias = 'argparse._SubParsersAction[argparse.ArgumentParser]'


class CliError(Exception):
    """A user error raised by a subcommand itself."""


def register_user_error(*types: type[BaseException]) -> None:
    """Subcommand modules add their own input-error types here."""
    global USER_ERRORS
    USER_ERRORS = tuple(dict.fromkeys(USER_ERRORS + types))


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """Add --robot."""
    parser.add_argument(
        '--robot', metavar='PATH', default=None,
        help="robot description YAML (default: the package's config/nikola.yaml)",
    )


def add_face_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --robot, --face and --face-seed."""
    add_robot_argument(parser)
    parser.add_argument(
        '--face', default='sim', metavar='SPEC',
        help="face backend: 'sim' (virtual face, default), 'ros' (a robot through the ROS "
             "graph) or MODULE:ATTR, a callable on PYTHONPATH returning an object with "
             "observe(commands) -> blendshapes",
    )
    parser.add_argument('--face-seed', type=int, default=0, help='seed of the virtual face')


def robot_from_args(args: argparse.Namespace) -> RobotDescription:
    """The robot description --robot names (the package's Nikola without one)."""
    return load_robot(args.robot)


def face_from_args(args: argparse.Namespace, robot: RobotDescription) -> FaceBackend:
    """The face backend --face names, for `robot`."""
    return resolve_face(args.face, robot, seed=args.face_seed)


def run_guarded(func: Callable[[argparse.Namespace], int | None], args: argparse.Namespace) -> int:
    """Run a subcommand; user errors become one line on stderr and exit status 2."""
    user_errors: tuple[type[BaseException], ...] = (CliError, *USER_ERRORS)
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print('face-retarget: interrupted', file=sys.stderr)
        return 130
    except user_errors as exc:
        message = exc.args[0] if len(exc.args) == 1 else str(exc)
        print(f'face-retarget {args.command}: error: {message}', file=sys.stderr)
        return 2
