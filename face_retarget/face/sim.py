"""The virtual face: a seeded, simulated robot face seen through a simulated ARKit camera.

It stands in for "Nikola + an iPhone looking at it" behind the same `observe` interface a real
robot has, and it is hard in the ways real faces are:

==================  =========================================================================
effect              model
==================  =========================================================================
actuator response   s = (u - rest) / (max - rest) above rest (and (rest - u) / (rest - min)
                    below rest for bidirectional actuators), then a dead zone d:
                    s' = max(0, (s - d) / (1 - d)), then saturation
                    r = (1 - exp(-k s')) / (1 - exp(-k)). Inside the dead zone dr/du = 0.
cross-coupling      drive z = r_above @ W + r_below @ W_below: a sparse matrix, one actuator
                    moves several shapes and one shape is moved by several actuators.
interactions        z += r_driver * r_actuator * v: an open jaw turns a smile into a stretch.
read-out            y = y0 + (1 - y0) tanh(z+) - y0 tanh(z-): saturating, and the resting
                    read-out y0 (the robot's default blendshapes) is not zero.
camera              y + N(0, noise_std) per read, clipped to [0, 1] (ARKit clamps).
invisible parts     actuators with no effect (tongue, neck) and shapes no actuator reaches.
asymmetry           left and right weights, dead zones and curvatures differ.
skin                rows with both sides of an antagonistic pair active are counted in
                    `tear_count` (a real face would tear); the read-out is still returned.
==================  =========================================================================

Parameters live in a YAML beside the robot description (`config/nikola_sim.yaml`);
`random_sim_parameters` makes a different, equally structured face for any robot description,
so tools can be checked on faces they were never tuned on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from face_retarget.face import arkit
from face_retarget.face.dynamics import (
    ActuatorState,
    DynamicsError,
    FaceDynamics,
    dynamics_from_dict,
    instant_dynamics,
    random_dynamics,
)
from face_retarget.face.robot import RobotDescription


class SimParameterError(ValueError):
    """Virtual face parameters that do not fit; the message names the file and field."""


@dataclass(frozen=True)
class SimParameters:
    """Arrays of the model above, in robot actuator order and canonical blendshape order."""

    default_readout: NDArray[np.float64]    # (B,)
    dead_zone: NDArray[np.float64]          # (C,)
    curvature: NDArray[np.float64]          # (C,)
    weights: NDArray[np.float64]            # (C, B) drives above rest
    weights_below: NDArray[np.float64]      # (C, B) drives below rest
    interaction_driver: NDArray[np.int64]     # (K,) actuator indices
    interaction_actuator: NDArray[np.int64]   # (K,)
    interaction_weights: NDArray[np.float64]    # (K, B)
    noise_std: float = 0.01
    dynamics: FaceDynamics | None = None   # how it moves in time (face.dynamics); None: at once


def sim_parameters_from_dict(
    data: Any, robot: RobotDescription, source: str = '<sim parameters>'
) -> SimParameters:
    """Validate parsed virtual-face parameters for `robot`; errors name `source` and the field."""
    def fail(where: str, problem: str) -> SimParameterError:
        return SimParameterError(f'{source}: {where}: {problem}')

    if not isinstance(data, dict):
        raise fail('(top level)', 'expected a mapping')
    if data.get('robot') not in (None, robot.name):
        raise fail('robot', f'parameters are for {data.get("robot")!r}, not {robot.name!r}')
    names = {n: i for i, n in enumerate(robot.actuator_names)}
    num_c, num_b = robot.num_actuators, arkit.NUM_BLENDSHAPES

    def shape_vector(mapping: Any, where: str) -> NDArray[np.float64]:
        vec = np.zeros(num_b)
        if not mapping:
            return vec
        if not isinstance(mapping, dict):
            raise fail(where, 'expected a mapping of ARKit names to numbers')
        for shape, value in mapping.items():
            if not arkit.is_blendshape(str(shape)):
                raise fail(where, f'unknown blendshape name {shape!r}')
            vec[arkit.blendshape_index(shape)] = float(value)
        return vec

    default = shape_vector(data.get('default_readout'), 'default_readout')
    if ((default < 0) | (default >= 1)).any():
        raise fail('default_readout', 'values must lie in [0, 1)')
    dead = np.zeros(num_c)
    curv = np.ones(num_c)
    w = np.zeros((num_c, num_b))
    wb = np.zeros((num_c, num_b))
    actuators = data.get('actuators') or {}
    for name, spec in actuators.items():
        if name not in names:
            raise fail(f'actuators.{name}', 'not an actuator of the robot description')
        k = names[name]
        spec = spec or {}
        dead[k] = float(spec.get('dead_zone', 0.0))
        curv[k] = float(spec.get('curvature', 1.0))
        if not 0.0 <= dead[k] < 1.0:
            raise fail(f'actuators.{name}.dead_zone', 'must lie in [0, 1)')
        if curv[k] <= 0:
            raise fail(f'actuators.{name}.curvature', 'must be positive')
        w[k] = shape_vector(spec.get('effects'), f'actuators.{name}.effects')
        wb[k] = shape_vector(spec.get('effects_below_rest'), f'actuators.{name}.effects_below_rest')
    drivers, acts, iw = [], [], []
    for i, item in enumerate(data.get('interactions') or []):
        for key in ('driver', 'actuator'):
            if item.get(key) not in names:
                raise fail(f'interactions[{i}].{key}', f'unknown actuator {item.get(key)!r}')
        drivers.append(names[item['driver']])
        acts.append(names[item['actuator']])
        iw.append(shape_vector(item.get('effects'), f'interactions[{i}].effects'))
    noise = float(data.get('noise_std', 0.01))
    if noise < 0:
        raise fail('noise_std', 'must be non-negative')
    try:
        dynamics = dynamics_from_dict(data['dynamics'], robot, source) if 'dynamics' in data else None
    except DynamicsError as exc:
        raise SimParameterError(str(exc)) from None
    return SimParameters(
        default_readout=default,
        dead_zone=dead,
        curvature=curv,
        weights=w,
        weights_below=wb,
        interaction_driver=np.array(drivers, dtype=np.int64),
        interaction_actuator=np.array(acts, dtype=np.int64),
        interaction_weights=np.array(iw, dtype=np.float64).reshape(-1, num_b),
        noise_std=noise,
        dynamics=dynamics,
    )


def load_sim_parameters(path: str | Path, robot: RobotDescription) -> SimParameters:
    """Read and validate a virtual-face parameter file for `robot`."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise SimParameterError(f'{path}: cannot read: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        raise SimParameterError(f'{path}: not valid YAML: {exc}') from None
    return sim_parameters_from_dict(data, robot, str(path))


def random_sim_parameters(
    robot: RobotDescription, seed: int, *, noise_std: float = 0.01
) -> SimParameters:
    """A different face of the same kind: random sparse couplings, dead zones, asymmetry.

    About a tenth of the actuators are invisible and each visible one drives 1-4 shapes, with
    one strong primary shape; a few interaction terms and a random resting read-out.
    """
    rng = np.random.default_rng(seed)
    num_c, num_b = robot.num_actuators, arkit.NUM_BLENDSHAPES
    w = np.zeros((num_c, num_b))
    wb = np.zeros((num_c, num_b))
    reachable = rng.permutation(num_b)[: max(1, int(0.8 * num_b))]
    visible = rng.random(num_c) > 0.1
    bidirectional = (robot.rest > robot.lower) & (robot.rest < robot.upper)
    for k in np.flatnonzero(visible):
        for target in (w, wb) if bidirectional[k] else (w,):
            n_eff = rng.integers(1, 5)
            shapes = rng.choice(reachable, size=n_eff, replace=False)
            target[k, shapes[0]] = rng.uniform(0.8, 1.6)
            target[k, shapes[1:]] = rng.uniform(-0.6, 0.5, size=n_eff - 1)
    n_int = min(6, num_c // 3)
    drivers = rng.choice(num_c, size=n_int)
    acts = rng.choice(num_c, size=n_int)
    iw = np.zeros((n_int, num_b))
    for i in range(n_int):
        shapes = rng.choice(reachable, size=2, replace=False)
        iw[i, shapes] = rng.uniform(-0.8, 0.8, size=2)
    default = np.zeros(num_b)
    rest_shapes = rng.choice(num_b, size=num_b // 3, replace=False)
    default[rest_shapes] = rng.uniform(0.02, 0.25, size=rest_shapes.size)
    return SimParameters(
        default_readout=default,
        dead_zone=np.where(rng.random(num_c) < 0.5, rng.uniform(0.1, 0.35, num_c), 0.0),
        curvature=rng.uniform(0.8, 3.0, num_c),
        weights=w,
        weights_below=wb,
        interaction_driver=drivers,
        interaction_actuator=acts,
        interaction_weights=iw,
        noise_std=noise_std,
        # A generator of its own, so the static face of a seed is what it always was.
        dynamics=random_dynamics(robot, np.random.default_rng([seed, 1])),
    )


class VirtualFace:
    """A simulated face behind both face-backend protocols (`face.backend`).

    `observe(commands) -> blendshapes`: the settled reading. `commands` is (N, C) in actuator
    units (values outside the range are clipped, as a valve would saturate); the result is
    (N, 52) raw blendshapes in [0, 1], canonical order.

    The timed protocol: `apply(commands)` starts the face moving (face.dynamics), `read()`
    returns the next camera frame `(t, blendshapes)` and advances the face's own clock by one
    frame, so a collection runs faster than real time while its robot time stays honest.
    `apply_at(t, commands)` and `capture(t)` do the same on a clock the caller keeps (the
    `virtual_face` node runs it in real time). Reads are noisy and seeded: the same seed gives
    the same sequence of reads.
    """

    def __init__(self, robot: RobotDescription, params: SimParameters, seed: int = 0) -> None:
        if params.weights.shape != (robot.num_actuators, arkit.NUM_BLENDSHAPES):
            raise SimParameterError(
                f'sim parameters have {params.weights.shape[0]} actuators, '
                f'robot {robot.name!r} has {robot.num_actuators}'
            )
        self.robot = robot
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.tear_count = 0
        self._lo, self._hi, self._rest = robot.lower, robot.upper, robot.rest
        self._span_up = np.where(self._hi > self._rest, self._hi - self._rest, 1.0)
        self._span_down = np.where(self._rest > self._lo, self._rest - self._lo, 1.0)
        # Constants of the response, once (the timed protocol evaluates it every frame).
        d, k = params.dead_zone, params.curvature
        self._inv_open = 1.0 / (1.0 - d)
        self._inv_norm = 1.0 / (1.0 - np.exp(-k))
        self._bidirectional = np.flatnonzero(np.abs(params.weights_below).sum(axis=1) > 0)
        self.dynamics = params.dynamics or instant_dynamics(robot)
        self.clock = 0.0
        self._state = ActuatorState(self.dynamics, robot)

    def _response(self, s: NDArray[np.float64],
                  columns: NDArray[np.intp] | slice = slice(None)) -> NDArray[np.float64]:
        d, k = self.params.dead_zone[columns], self.params.curvature[columns]
        s = np.maximum(0.0, (s - d) * self._inv_open[columns])
        return (1.0 - np.exp(-k * s)) * self._inv_norm[columns]

    def expected(self, commands: ArrayLike) -> NDArray[np.float64]:
        """The noise-free read-out: what the face does, before the camera's jitter."""
        # minimum/maximum, not np.clip: its wrapper costs more than the arithmetic here, and
        # the timed protocol evaluates this every camera frame.
        u = np.minimum(np.maximum(np.atleast_2d(np.asarray(commands, dtype=np.float64)), self._lo),
                       self._hi)
        p = self.params
        above = self._response(np.minimum(np.maximum((u - self._rest) / self._span_up, 0.0), 1.0))
        z = above @ p.weights
        if self._bidirectional.size:   # only actuators whose rest lies inside the range
            b = self._bidirectional
            below = self._response(
                np.minimum(np.maximum((self._rest[b] - u[:, b]) / self._span_down[b], 0.0), 1.0), b)
            z += below @ p.weights_below[b]
        if p.interaction_driver.size:
            gate = above[:, p.interaction_driver] * above[:, p.interaction_actuator]
            z += gate @ p.interaction_weights
        # y0 + (1 - y0) tanh(z) for z > 0, y0 + y0 tanh(z) below: saturating both ways.
        y0 = p.default_readout
        readout: NDArray[np.float64] = y0 + np.tanh(z) * np.where(z > 0.0, 1.0 - y0, y0)
        return readout

    def observe(self, commands: ArrayLike) -> NDArray[np.float64]:
        """Noisy raw blendshapes (N, 52) for commands (N, C); counts skin tears."""
        commands = np.atleast_2d(np.asarray(commands, dtype=np.float64))
        if commands.ndim != 2 or commands.shape[1] != self.robot.num_actuators:
            raise ValueError(
                f'expected commands of shape (N, {self.robot.num_actuators}), got {commands.shape}'
            )
        if not np.isfinite(commands).all():
            raise ValueError('commands contain NaN or inf')
        self.tear_count += int(self.robot.violations(self.robot.clip(commands)).sum())
        return self._camera(self.expected(commands))

    def _camera(self, clean: NDArray[np.float64]) -> NDArray[np.float64]:
        noisy = clean + self.rng.normal(0.0, self.params.noise_std, size=clean.shape)
        return np.minimum(np.maximum(noisy, 0.0), 1.0)

    # ---- the timed protocol ------------------------------------------------------------------
    @property
    def camera_rate(self) -> float:
        """Frames per second of the simulated camera (the sim parameters' dynamics)."""
        return self.dynamics.camera_rate

    def _checked_row(self, commands: ArrayLike) -> NDArray[np.float64]:
        row = np.asarray(commands, dtype=np.float64).reshape(-1)
        if row.shape != (self.robot.num_actuators,):
            raise ValueError(f'expected {self.robot.num_actuators} commands, got shape {row.shape}')
        if not np.isfinite(row).all():
            raise ValueError('commands contain NaN or inf')
        self.tear_count += int(self.robot.violations(self.robot.clip(row)).sum())
        return row

    def apply_at(self, t: float, commands: ArrayLike) -> None:
        """The face starts moving toward `commands` (C,) at time t of the caller's clock."""
        self._state.send(t, self._checked_row(commands))

    def capture(self, t: float) -> NDArray[np.float64]:
        """A camera frame captured at time t (52,): the face as it is then, plus noise."""
        frame: NDArray[np.float64] = self._camera(self.expected(self._state.advance(t)[None, :]))[0]
        return frame

    def apply(self, commands: ArrayLike) -> float:
        """Timed protocol: start moving toward `commands` (C,) now; returns now (face clock)."""
        self.apply_at(self.clock, commands)
        return self.clock

    def read(self) -> tuple[float, NDArray[np.float64]]:
        """Timed protocol: the next camera frame; the clock moves on by one frame period.

        The frame delivered at t shows the face `camera_delay` frames earlier.
        """
        self.clock += self.dynamics.frame_period
        captured_at = self.clock - self.dynamics.camera_latency
        return self.clock, self.capture(max(captured_at, self._state.time))


def sim_parameters_path(robot: RobotDescription) -> Path | None:
    """`<robot file stem>_sim.yaml` beside the robot description, if there is one."""
    if not robot.source:
        return None
    src = Path(robot.source)
    path = src.with_name(f'{src.stem}_sim.yaml')
    return path if path.is_file() else None


def make_virtual_face(
    robot: RobotDescription, seed: int = 0, params_path: str | Path | None = None
) -> VirtualFace:
    """The default virtual face for a robot: its parameter file, else a seeded random face."""
    path = Path(params_path) if params_path else sim_parameters_path(robot)
    params = (
        load_sim_parameters(path, robot) if path else random_sim_parameters(robot, seed=seed)
    )
    return VirtualFace(robot, params, seed=seed)
