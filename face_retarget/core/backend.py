"""The face backend: the seam between tools and faces (virtual, a user's simulator, a robot).

A backend is any object with ``observe(commands) -> blendshapes``: commands an (N, C) float
array in actuator units (the robot description's ranges), the result an (N, 52) array of raw
blendshapes in [0, 1], canonical ARKit order. A backend may also have ``close()``.

Tools name a backend with ``--face``: ``sim`` (the virtual face) or ``MODULE:ATTR``, where ATTR
is a callable importable from PYTHONPATH that returns a backend. It is called with
``robot=<RobotDescription>`` if it takes a ``robot`` parameter, with the description as its
only argument if it takes one required parameter, and with no arguments otherwise.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Protocol, runtime_checkable

import numpy as np

from face_retarget.core import arkit
from face_retarget.core.robot import RobotDescription


class FaceBackendError(RuntimeError):
    """A backend that cannot be loaded or that returned something unusable."""


@runtime_checkable
class FaceBackend(Protocol):
    def observe(self, commands: np.ndarray) -> np.ndarray: ...


def _call_factory(factory, robot: RobotDescription):
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return factory()
    if 'robot' in params:
        return factory(robot=robot)
    required = [
        p for p in params.values()
        if p.default is inspect.Parameter.empty
        and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]
    return factory(robot) if len(required) == 1 else factory()


def resolve_face(spec: str, robot: RobotDescription, seed: int = 0) -> FaceBackend:
    """Build the backend named by a ``--face`` value."""
    if spec == 'sim':
        from face_retarget.core.sim import make_virtual_face

        return make_virtual_face(robot, seed=seed)
    if spec == 'ros':
        try:
            from face_retarget.nodes.ros_face import RosFaceBackend
        except ImportError as exc:
            raise FaceBackendError(f"--face ros: the ROS-backed face is unavailable: {exc}") from None
        return RosFaceBackend(robot)
    module_name, sep, attr = spec.partition(':')
    if not sep or not module_name or not attr:
        raise FaceBackendError(
            f"--face {spec!r}: expected 'sim', 'ros' or MODULE:ATTR (a callable returning a backend)"
        )
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise FaceBackendError(f'--face {spec!r}: cannot import {module_name!r}: {exc}') from None
    try:
        factory = getattr(module, attr)
    except AttributeError:
        raise FaceBackendError(f'--face {spec!r}: module {module_name!r} has no {attr!r}') from None
    if not callable(factory):
        raise FaceBackendError(f'--face {spec!r}: {attr!r} is not callable')
    backend = _call_factory(factory, robot)
    if not callable(getattr(backend, 'observe', None)):
        raise FaceBackendError(f'--face {spec!r}: {attr}() returned an object without observe()')
    return backend


def observe_checked(backend: FaceBackend, commands: np.ndarray) -> np.ndarray:
    """Call a backend and check what it returned: (N, 52), finite, clamped to [0, 1]."""
    commands = np.atleast_2d(np.asarray(commands, dtype=np.float64))
    result = np.asarray(backend.observe(commands), dtype=np.float64)
    expected = (commands.shape[0], arkit.NUM_BLENDSHAPES)
    if result.shape != expected:
        raise FaceBackendError(
            f'{type(backend).__name__}.observe returned shape {result.shape}, expected {expected}'
        )
    if not np.isfinite(result).all():
        raise FaceBackendError(f'{type(backend).__name__}.observe returned NaN or inf')
    return np.clip(result, 0.0, 1.0)
