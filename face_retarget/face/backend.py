"""The face backend: the seam between tools and faces (virtual, a user's simulator, a robot).

A backend offers one protocol or both:

- settled: ``observe(commands) -> blendshapes``: commands an (N, C) float array in actuator
  units (the robot description's ranges), the result an (N, 52) array of raw blendshapes in
  [0, 1], canonical ARKit order, each read once the face has settled;
- timed: ``camera_rate`` (frames per second of the camera that reads the face),
  ``apply(commands)`` ((C,) in actuator units: the face starts moving toward them now; it may
  return the face-clock time at which the command took effect, else the time of the last
  frame read counts) and
  ``read() -> (t, blendshapes)``: the next camera frame, t in seconds on the face's own
  monotonic clock, blendshapes (52,) raw in [0, 1]. A real robot blocks in `read` until its
  camera's next frame; a simulator advances its own clock by one frame per read.

A backend may also have ``close()``. `data.timed` reads a timed face (settle detection, robot
time); `data.timed.settled` gives a timed-only face the settled protocol.

Tools name a backend with ``--face``: ``sim`` (the virtual face) or ``MODULE:ATTR``, where ATTR
is a callable importable from PYTHONPATH that returns a backend. It is called with
``robot=<RobotDescription>`` if it takes a ``robot`` parameter, with the description as its
only argument if it takes one required parameter, and with no arguments otherwise.

Named backends come from a registry: ``sim`` is built in, and installed packages add names
through the ``face_retarget.faces`` entry-point group (this package's own ``ros`` backend is
declared there by the ROS side, `face_retarget.nodes.ros_face`, so this module never imports
ROS). `register_face` adds a name at run time.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any, Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from face_retarget.face import arkit
from face_retarget.face.robot import RobotDescription


class FaceBackendError(RuntimeError):
    """A backend that cannot be loaded or that returned something unusable."""


@runtime_checkable
class FaceBackend(Protocol):
    """The settled protocol: a virtual face, a user's simulator, a real robot."""

    def observe(self, commands: np.ndarray) -> np.ndarray:
        """Raw blendshapes (N, 52) in [0, 1] for commands (N, C) in actuator units."""
        ...


@runtime_checkable
class TimedFace(Protocol):
    """The timed protocol."""

    camera_rate: float

    def apply(self, commands: np.ndarray) -> float | None:
        """Start moving toward commands (C,) now; may return the face-clock time it did."""
        ...

    def read(self) -> tuple[float, np.ndarray]:
        """The next camera frame: (face-clock seconds, raw blendshapes (52,))."""
        ...


def has_observe(face: object) -> bool:
    """Whether `face` offers the settled protocol."""
    return callable(getattr(face, 'observe', None))


def is_timed(face: object) -> bool:
    """Whether `face` offers the timed protocol."""
    return (callable(getattr(face, 'apply', None)) and callable(getattr(face, 'read', None))
            and hasattr(face, 'camera_rate'))


def face_name(face: object) -> str:
    """How errors name a face: its `name` if it has one, else its type."""
    name = getattr(face, 'name', None)
    return name if isinstance(name, str) and name else type(face).__name__


FACE_ENTRY_POINTS = 'face_retarget.faces'
FaceFactory = Callable[..., Any]
_REGISTRY: dict[str, FaceFactory] = {}


def register_face(name: str, factory: FaceFactory) -> None:
    """Make ``--face NAME`` build `factory(robot=..., seed=...)` (the parameters it takes)."""
    if ':' in name or not name:
        raise ValueError(f'face backend name {name!r} must be non-empty and contain no colon')
    _REGISTRY[name] = factory


def _virtual_face(robot: RobotDescription, seed: int = 0) -> FaceBackend:
    from face_retarget.face.sim import make_virtual_face  # lazily: most callers never need it

    return make_virtual_face(robot, seed=seed)


def _hard_virtual_face(robot: RobotDescription, seed: int = 0) -> FaceBackend:
    from face_retarget.face.hard import make_hard_face

    return make_hard_face(robot, seed=seed)


register_face('sim', _virtual_face)
register_face('sim-hard', _hard_virtual_face)   # face.hard: weak, redundant, saturating


def registered_faces() -> dict[str, FaceFactory | None]:
    """Backend names: registered factories, and entry points (None: not loaded yet)."""
    names: dict[str, FaceFactory | None] = {ep.name: None for ep in entry_points(group=FACE_ENTRY_POINTS)}
    names.update(_REGISTRY)
    return names


def _named_factory(spec: str) -> FaceFactory | None:
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    for ep in entry_points(group=FACE_ENTRY_POINTS, name=spec):
        try:
            factory: FaceFactory = ep.load()
        except Exception as exc:  # a plugin's own import error: say which and why
            raise FaceBackendError(f'--face {spec}: the backend {ep.value} cannot be loaded: '
                                   f'{exc}') from None
        return factory
    return None


def _call_factory(factory: FaceFactory, robot: RobotDescription, seed: int) -> object:
    """Call a factory with what it asks for: ``robot=`` and ``seed=`` if it names them, else
    the description as its one required positional argument, else nothing."""
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return factory()
    kwargs: dict[str, Any] = {}
    if 'robot' in params:
        kwargs['robot'] = robot
    if 'seed' in params:
        kwargs['seed'] = seed
    if kwargs:
        return factory(**kwargs)
    required = [
        p for p in params.values()
        if p.default is inspect.Parameter.empty
        and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]
    return factory(robot) if len(required) == 1 else factory()


def resolve_face(spec: str, robot: RobotDescription, seed: int = 0) -> FaceBackend | TimedFace:
    """Build the backend named by a ``--face`` value: a registered name or MODULE:ATTR."""
    factory = _named_factory(spec)
    if factory is not None:
        return _checked_backend(_call_factory(factory, robot, seed),
                                f'--face {spec}: the backend has neither observe() nor the timed '
                                'protocol (camera_rate, apply(), read())')
    module_name, sep, attr = spec.partition(':')
    if not sep or not module_name or not attr:
        known = ', '.join(repr(n) for n in sorted(registered_faces()))
        raise FaceBackendError(
            f"--face {spec!r}: expected one of {known} or MODULE:ATTR (a callable returning a "
            'backend)'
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
    return _checked_backend(_call_factory(factory, robot, seed),
                            f'--face {spec!r}: {attr}() returned an object without observe() or '
                            'the timed protocol (camera_rate, apply(), read())')


def _checked_backend(backend: object, problem: str) -> FaceBackend | TimedFace:
    """`backend` if it offers observe() or the timed protocol, else FaceBackendError(problem)."""
    if not (has_observe(backend) or is_timed(backend)):
        raise FaceBackendError(problem)
    # getattr, not isinstance(FaceBackend): from Python 3.12 a runtime protocol check ignores
    # an observe() that a proxy object provides through __getattr__.
    return cast('FaceBackend | TimedFace', backend)


def observe_checked(backend: FaceBackend, commands: ArrayLike) -> NDArray[np.float64]:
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
