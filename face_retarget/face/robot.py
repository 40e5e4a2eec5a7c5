"""Robot description: the one source of truth for a face's actuators, ranges and pairs.

A description is a YAML file (`config/nikola.yaml` is the reference)::

    name: nikola
    actuators:                       # order = command vector order
      - {name: brow_inner_raise_l, min: 0, max: 255, rest: 0}
    antagonistic_pairs:              # never both active: it would tear the skin
      - [upper_lid_close_l, upper_lid_open_l]
    blendshapes: arkit               # or an explicit list of ARKit names
    settle_time: 1.0                 # seconds to wait after a command before reading the face

An actuator is *active* when its command is above its `min`. Everything here is a pure function
of numpy arrays of shape (N, C) in actuator units.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from face_retarget.face import arkit


class RobotDescriptionError(ValueError):
    """A robot description that cannot be used; the message names the file and field."""


@dataclass(frozen=True)
class Actuator:
    """One actuator: its name and command range, and its resting command."""

    name: str
    min: float
    max: float
    rest: float


@dataclass(frozen=True)
class RobotDescription:
    """A robot face: actuators in command order, antagonistic pairs, judged blendshapes, settle time."""

    name: str
    actuators: tuple[Actuator, ...]
    antagonistic_pairs: tuple[tuple[int, int], ...]
    blendshapes: tuple[str, ...] = arkit.ARKIT_NAMES
    settle_time: float = 1.0
    source: str = field(default='', compare=False)

    # ---- derived views -------------------------------------------------------------------
    @property
    def num_actuators(self) -> int:
        """C, the length of a command vector."""
        return len(self.actuators)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        """Actuator names in command order."""
        return tuple(a.name for a in self.actuators)

    @property
    def lower(self) -> NDArray[np.float64]:
        """(C,) each actuator's minimum command."""
        return np.array([a.min for a in self.actuators], dtype=np.float64)

    @property
    def upper(self) -> NDArray[np.float64]:
        """(C,) each actuator's maximum command."""
        return np.array([a.max for a in self.actuators], dtype=np.float64)

    @property
    def rest(self) -> NDArray[np.float64]:
        """(C,) each actuator's resting command."""
        return np.array([a.rest for a in self.actuators], dtype=np.float64)

    @property
    def blendshape_indices(self) -> NDArray[np.int64]:
        """Canonical indices of the blendshapes this robot is judged on."""
        return np.array([arkit.blendshape_index(n) for n in self.blendshapes], dtype=np.int64)

    @property
    def blendshape_mask(self) -> NDArray[np.float32]:
        """(52,) float32: 1 on the blendshapes this robot is judged on, 0 elsewhere."""
        mask = np.zeros(arkit.NUM_BLENDSHAPES, dtype=np.float32)
        mask[self.blendshape_indices] = 1.0
        return mask

    def to_dict(self) -> dict[str, Any]:
        """The description as the mapping its YAML file holds."""
        return {
            'name': self.name,
            'actuators': [
                {'name': a.name, 'min': a.min, 'max': a.max, 'rest': a.rest}
                for a in self.actuators
            ],
            'antagonistic_pairs': [
                [self.actuators[i].name, self.actuators[j].name]
                for i, j in self.antagonistic_pairs
            ],
            'blendshapes': (
                'arkit' if self.blendshapes == arkit.ARKIT_NAMES else list(self.blendshapes)
            ),
            'settle_time': self.settle_time,
        }

    def to_yaml(self) -> str:
        """The description as YAML text (what model files and collection bags carry)."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def fingerprint(self) -> str:
        """Stable hash of what matters for a model: names, ranges, pairs, blendshapes."""
        text = json.dumps(self.to_dict() | {'settle_time': None}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ---- command-space maths -------------------------------------------------------------
    def normalise(self, commands: ArrayLike) -> NDArray[np.float64]:
        """Actuator units -> [-1, 1] (the paper's eq. 1, generalised to any range)."""
        lo, hi = self.lower, self.upper
        return 2.0 * (np.asarray(commands, dtype=np.float64) - lo) / (hi - lo) - 1.0

    def denormalise(self, normalised: ArrayLike) -> NDArray[np.float64]:
        """[-1, 1] -> actuator units (the inverse of `normalise`)."""
        lo, hi = self.lower, self.upper
        return (np.asarray(normalised, dtype=np.float64) + 1.0) * 0.5 * (hi - lo) + lo

    def clip(self, commands: ArrayLike) -> NDArray[np.float64]:
        """Commands clipped to each actuator's range."""
        return np.clip(commands, self.lower, self.upper)

    def skin_constraint(self, commands: ArrayLike) -> NDArray[np.float64]:
        """Never both sides of an antagonistic pair active.

        For each pair the smaller activation (above `min`) is subtracted from the larger and
        the smaller side is set to its `min` (the paper, section III-D). Input (N, C) or (C,).
        """
        out = np.array(commands, dtype=np.float64, copy=True)
        flat = out.reshape(-1, self.num_actuators)
        lo = self.lower
        for i, j in self.antagonistic_pairs:
            a = flat[:, i] - lo[i]
            b = flat[:, j] - lo[j]
            both = (a > 0) & (b > 0)
            diff = a - b
            flat[:, i] = np.where(both, lo[i] + np.maximum(diff, 0.0), flat[:, i])
            flat[:, j] = np.where(both, lo[j] + np.maximum(-diff, 0.0), flat[:, j])
        return out

    def make_safe(self, commands: ArrayLike) -> NDArray[np.float64]:
        """Round, clip to range and apply the skin constraint: what may be sent to a face."""
        commands = np.asarray(commands, dtype=np.float64)
        return self.skin_constraint(self.clip(np.rint(commands)))

    def violations(self, commands: ArrayLike) -> NDArray[np.bool_]:
        """Boolean (N,) mask of rows that break a range or an antagonistic pair."""
        c = np.atleast_2d(np.asarray(commands, dtype=np.float64))
        bad = ~np.isfinite(c).all(axis=1, keepdims=False)
        bad |= ((c < self.lower) | (c > self.upper)).any(axis=1)
        lo = self.lower
        for i, j in self.antagonistic_pairs:
            bad |= (c[:, i] > lo[i]) & (c[:, j] > lo[j])
        return np.asarray(bad, dtype=np.bool_)   # `all(axis=1)` is typed as maybe a scalar

    def sample_commands(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """The paper's collection rule: uniform in range, one side of every pair zeroed."""
        lo, hi = self.lower, self.upper
        commands = np.rint(rng.uniform(lo, hi, size=(n, self.num_actuators)))
        for i, j in self.antagonistic_pairs:
            zero_first = rng.random(n) < 0.5
            commands[zero_first, i] = lo[i]
            commands[~zero_first, j] = lo[j]
        return commands


# ---- loading and validation --------------------------------------------------------------
def _fail(source: str, field_name: str, problem: str) -> RobotDescriptionError:
    return RobotDescriptionError(f'{source}: {field_name}: {problem}')


def robot_from_dict(data: Any, source: str = '<robot description>') -> RobotDescription:
    """Validate a parsed description; every error names the file and the field."""
    if not isinstance(data, dict):
        raise _fail(source, '(top level)', 'expected a mapping')
    name = data.get('name')
    if not isinstance(name, str) or not name:
        raise _fail(source, 'name', 'missing or not a string')

    raw_actuators = data.get('actuators')
    if not isinstance(raw_actuators, list) or not raw_actuators:
        raise _fail(source, 'actuators', 'missing or empty list')
    actuators: list[Actuator] = []
    seen: dict[str, int] = {}
    for k, item in enumerate(raw_actuators):
        where = f'actuators[{k}]'
        if not isinstance(item, dict):
            raise _fail(source, where, 'expected a mapping with name, min, max, rest')
        a_name = item.get('name')
        if not isinstance(a_name, str) or not a_name:
            raise _fail(source, f'{where}.name', 'missing or not a string')
        where = f'actuators[{k}] ({a_name})'
        if a_name in seen:
            raise _fail(source, f'{where}.name', f'duplicate actuator name {a_name!r}')
        values: dict[str, float] = {}
        for key, default in (('min', 0), ('max', 255), ('rest', None)):
            value = item.get(key, default)
            if value is None:
                value = values.get('min', 0)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _fail(source, f'{where}.{key}', f'not a number: {value!r}')
            if not np.isfinite(value):
                raise _fail(source, f'{where}.{key}', f'not finite: {value!r}')
            values[key] = float(value)
        if values['min'] >= values['max']:
            raise _fail(source, f'{where}', f'min ({values["min"]:g}) >= max ({values["max"]:g})')
        if not values['min'] <= values['rest'] <= values['max']:
            raise _fail(
                source, f'{where}.rest',
                f'{values["rest"]:g} outside [{values["min"]:g}, {values["max"]:g}]',
            )
        unknown = set(item) - {'name', 'min', 'max', 'rest'}
        if unknown:
            raise _fail(source, where, f'unknown keys {sorted(unknown)}')
        seen[a_name] = k
        actuators.append(Actuator(a_name, values['min'], values['max'], values['rest']))

    pairs: list[tuple[int, int]] = []
    for k, pair in enumerate(data.get('antagonistic_pairs') or []):
        where = f'antagonistic_pairs[{k}]'
        if not isinstance(pair, list) or len(pair) != 2:
            raise _fail(source, where, f'expected a list of two actuator names, got {pair!r}')
        for member in pair:
            if member not in seen:
                raise _fail(source, where, f'unknown pair member {member!r}')
        if pair[0] == pair[1]:
            raise _fail(source, where, f'an actuator cannot oppose itself ({pair[0]!r})')
        pairs.append((seen[pair[0]], seen[pair[1]]))

    raw_shapes = data.get('blendshapes', 'arkit')
    if raw_shapes == 'arkit':
        shapes = arkit.ARKIT_NAMES
    elif isinstance(raw_shapes, list) and raw_shapes:
        canon = []
        for k, shape in enumerate(raw_shapes):
            if not isinstance(shape, str) or not arkit.is_blendshape(shape):
                raise _fail(source, f'blendshapes[{k}]', f'unknown blendshape name {shape!r}')
            canon.append(arkit.canonical_name(shape))
        if len(set(canon)) != len(canon):
            raise _fail(source, 'blendshapes', 'duplicate blendshape names')
        shapes = tuple(canon)
    else:
        raise _fail(source, 'blendshapes', f"expected 'arkit' or a list of names, got {raw_shapes!r}")

    settle = data.get('settle_time', 1.0)
    if isinstance(settle, bool) or not isinstance(settle, (int, float)) or not settle >= 0:
        raise _fail(source, 'settle_time', f'expected a non-negative number, got {settle!r}')

    unknown = set(data) - {'name', 'actuators', 'antagonistic_pairs', 'blendshapes', 'settle_time'}
    if unknown:
        raise _fail(source, '(top level)', f'unknown keys {sorted(unknown)}')
    return RobotDescription(
        name=name,
        actuators=tuple(actuators),
        antagonistic_pairs=tuple(pairs),
        blendshapes=shapes,
        settle_time=float(settle),
        source=source,
    )


def robot_from_yaml(text: str, source: str = '<robot description>') -> RobotDescription:
    """Parse and validate a description from YAML text; errors name `source` and the field."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RobotDescriptionError(f'{source}: not valid YAML: {exc}') from None
    return robot_from_dict(data, source)


def load_robot(path: str | Path | None = None) -> RobotDescription:
    """Load and validate a robot description; None means the package's Nikola."""
    from face_retarget.face.paths import config_file

    path = Path(path) if path is not None else config_file('nikola.yaml')
    try:
        text = path.read_text()
    except OSError as exc:
        raise RobotDescriptionError(f'{path}: cannot read: {exc.strerror or exc}') from None
    return robot_from_yaml(text, str(path))
