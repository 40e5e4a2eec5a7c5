"""Arguments and error handling shared by every `face-retarget` subcommand."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TypeAlias

from face_retarget.data.bagio import BagError
from face_retarget.data.collection import COLLECT_SETTLE_MODES
from face_retarget.data.livelink import LiveLinkFormatError
from face_retarget.data.settle import DEFAULT_SETTLE, SettleError
from face_retarget.data.timed import settled
from face_retarget.face.backend import FaceBackend, FaceBackendError, TimedFace, resolve_face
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
    SettleError,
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
             "observe(commands) -> blendshapes and/or the timed protocol (camera_rate, "
             "apply(commands), read() -> (t, blendshapes))",
    )
    parser.add_argument('--face-seed', type=int, default=0, help='seed of the virtual face')


def robot_from_args(args: argparse.Namespace) -> RobotDescription:
    """The robot description --robot names (the package's Nikola without one)."""
    return load_robot(args.robot)


def face_from_args(args: argparse.Namespace, robot: RobotDescription) -> FaceBackend | TimedFace:
    """The face backend --face names, for `robot` (either protocol, or both)."""
    return resolve_face(args.face, robot, seed=args.face_seed)


def settled_face_from_args(args: argparse.Namespace, robot: RobotDescription) -> FaceBackend:
    """The face with `observe` (a timed-only face is read once it has come to rest)."""
    return settled(face_from_args(args, robot), robot)


def add_settle_arguments(parser: argparse.ArgumentParser) -> None:
    """--settle and --settle-time, for the commands that collect."""
    parser.add_argument(
        '--settle', choices=COLLECT_SETTLE_MODES, default=None,
        help='timed faces: read each sample once the camera shows the face at rest (auto), as '
             'soon as its approach to rest can be extrapolated (predict), or after '
             f'--settle-time (fixed, as the paper does); default {DEFAULT_SETTLE}. observe: the '
             "face's own settled reading (a face with observe(); no robot time is measured)")
    parser.add_argument(
        '--settle-time', type=float, default=None, metavar='SECONDS',
        help="the fixed wait, and the cap of auto and predict (default: the robot "
             "description's settle_time)")


def settle_summary(result: object) -> str | None:
    """Robot time and settle times of a collection (timed faces), one line each."""
    stats = getattr(result, 'stats', None)
    if stats is None or not stats.settle_times:
        return None
    import numpy as np

    times = np.asarray(stats.settle_times)
    total = getattr(result, 'robot_seconds', 0.0) or 0.0
    return (f'  robot time {total:.1f} s ({total / 3600:.2f} h) in all runs; this run: '
            f'{times.size} samples, settle {stats.mode}: mean {times.mean() * 1000:.0f} ms, p95 '
            f'{np.percentile(times, 95) * 1000:.0f} ms, {stats.capped} capped\n'
            f'  camera noise (median) {stats.noise_median:.4f}, dead time '
            f'{stats.dead_time * 1000:.0f} ms, time scale {stats.time_constant * 1000:.0f} ms, '
            f'stillness window {stats.window} frames'
            + (f'\n  predicted from the approach: {stats.predicted} samples (tail fit of '
               f'{stats.predict_frames} frames)' if stats.mode == 'predict' else ''))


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
