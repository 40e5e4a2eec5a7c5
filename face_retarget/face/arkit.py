"""ARKit's 52 blendshapes: canonical order and name mapping from other tools.

ARKit hands out a dictionary, Live Link Face (CSV and UDP) uses PascalCase names and its own
column order, MediaPipe uses camelCase names in alphabetical order with a `_neutral` entry and no
`tongueOut`. Everything inside this project is a vector in the canonical order below, so every
input is mapped *by name*, case-insensitively, never by position.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

# The canonical order used by Unreal's Live Link and the Live Link Face UDP stream.
ARKIT_NAMES: tuple[str, ...] = (
    'eyeBlinkLeft', 'eyeLookDownLeft', 'eyeLookInLeft', 'eyeLookOutLeft', 'eyeLookUpLeft',
    'eyeSquintLeft', 'eyeWideLeft', 'eyeBlinkRight', 'eyeLookDownRight', 'eyeLookInRight',
    'eyeLookOutRight', 'eyeLookUpRight', 'eyeSquintRight', 'eyeWideRight', 'jawForward',
    'jawLeft', 'jawRight', 'jawOpen', 'mouthClose', 'mouthFunnel', 'mouthPucker', 'mouthLeft',
    'mouthRight', 'mouthSmileLeft', 'mouthSmileRight', 'mouthFrownLeft', 'mouthFrownRight',
    'mouthDimpleLeft', 'mouthDimpleRight', 'mouthStretchLeft', 'mouthStretchRight',
    'mouthRollLower', 'mouthRollUpper', 'mouthShrugLower', 'mouthShrugUpper', 'mouthPressLeft',
    'mouthPressRight', 'mouthLowerDownLeft', 'mouthLowerDownRight', 'mouthUpperUpLeft',
    'mouthUpperUpRight', 'browDownLeft', 'browDownRight', 'browInnerUp', 'browOuterUpLeft',
    'browOuterUpRight', 'cheekPuff', 'cheekSquintLeft', 'cheekSquintRight', 'noseSneerLeft',
    'noseSneerRight', 'tongueOut',
)
NUM_BLENDSHAPES = len(ARKIT_NAMES)

# Live Link Face appends these head and eye rotations (radians) after the 52 shapes.
LIVELINK_ROTATIONS: tuple[str, ...] = (
    'HeadYaw', 'HeadPitch', 'HeadRoll', 'LeftEyeYaw', 'LeftEyePitch', 'LeftEyeRoll',
    'RightEyeYaw', 'RightEyePitch', 'RightEyeRoll',
)

def normalise_name(name: str) -> str:
    """Key used for matching: ARKit, PascalCase and MediaPipe spellings compare equal."""
    return name.strip().replace('_', '').lower()


_INDEX = {normalise_name(name): i for i, name in enumerate(ARKIT_NAMES)}

# Names other tools send that are not blendshapes: accepted and ignored, never an error.
_IGNORED = {normalise_name(n) for n in (*LIVELINK_ROTATIONS, '_neutral', 'neutral')}

# MediaPipe's FaceLandmarker gives 52 categories: `_neutral` and the ARKit names without
# tongueOut. A frame carrying `_neutral` is MediaPipe's, and its tongueOut is 0 (not missing).
MEDIAPIPE_MARKER = '_neutral'
MEDIAPIPE_ABSENT: tuple[str, ...] = ('tongueOut',)
MEDIAPIPE_NAMES: tuple[str, ...] = (
    MEDIAPIPE_MARKER, *sorted((n for n in ARKIT_NAMES if n not in MEDIAPIPE_ABSENT), key=str.lower))


def blendshape_index(name: str) -> int:
    """Index of a blendshape in canonical order; raises KeyError naming the bad name."""
    try:
        return _INDEX[normalise_name(name)]
    except KeyError:
        raise KeyError(f'unknown ARKit blendshape name {name!r}') from None


def is_blendshape(name: str) -> bool:
    """Whether `name` is one of the 52 ARKit blendshapes (any spelling)."""
    return normalise_name(name) in _INDEX


def is_ignored_name(name: str) -> bool:
    """Names of non-blendshape channels (head rotations, MediaPipe's `_neutral`)."""
    return normalise_name(name) in _IGNORED


def canonical_name(name: str) -> str:
    """The canonical ARKit spelling of a blendshape name; KeyError if it is not one."""
    return ARKIT_NAMES[blendshape_index(name)]


def from_mapping(
    values: Mapping[str, float],
    *,
    require_all: bool = True,
    fill: float = 0.0,
) -> NDArray[np.float64]:
    """A name -> value mapping (ARKit, Live Link, MediaPipe spelling) to a canonical vector.

    Unknown names raise KeyError; non-blendshape channels are ignored. With `require_all`,
    a missing blendshape raises KeyError, except tongueOut in a MediaPipe frame (one with
    `_neutral`): MediaPipe never gives it, so it is 0.
    """
    out = np.full(NUM_BLENDSHAPES, float(fill))
    missing = np.ones(NUM_BLENDSHAPES, dtype=bool)   # a NaN value is a value, not a gap
    if any(normalise_name(name) == normalise_name(MEDIAPIPE_MARKER) for name in values):
        for name in MEDIAPIPE_ABSENT:
            out[blendshape_index(name)] = 0.0
            missing[blendshape_index(name)] = False
    for name, value in values.items():
        if is_ignored_name(name):
            continue
        idx = blendshape_index(name)
        out[idx] = float(value)
        missing[idx] = False
    if require_all and missing.any():
        names = [ARKIT_NAMES[i] for i in np.flatnonzero(missing)]
        raise KeyError(f'missing blendshapes: {", ".join(names)}')
    return out


def to_mapping(vector: ArrayLike) -> dict[str, float]:
    """Canonical vector -> {ARKit name: value}."""
    vector = np.asarray(vector, dtype=float).reshape(-1)
    if vector.shape[0] != NUM_BLENDSHAPES:
        raise ValueError(f'expected {NUM_BLENDSHAPES} blendshapes, got {vector.shape[0]}')
    return {name: float(v) for name, v in zip(ARKIT_NAMES, vector)}


def column_indices(header: Iterable[str]) -> dict[int, int]:
    """Map column positions of a header (any order, any case) to canonical indices.

    Columns that are not blendshapes are left out. Raises KeyError listing missing shapes.
    """
    mapping: dict[int, int] = {}
    for col, name in enumerate(header):
        if is_blendshape(name):
            mapping[col] = blendshape_index(name)
    found = set(mapping.values())
    if len(found) != NUM_BLENDSHAPES:
        missing = [ARKIT_NAMES[i] for i in range(NUM_BLENDSHAPES) if i not in found]
        raise KeyError(f'missing blendshape columns: {", ".join(missing)}')
    return mapping


def calibrate(raw: ArrayLike, neutral: ArrayLike) -> NDArray[np.float64]:
    """Calibrated blendshapes: raw minus a neutral (robot default or user), clipped to [0, 1].

    The paper (III-B, III-D): the surrogate learns calibrated robot readings, and a person's
    frames are calibrated with their own neutral, so that both meet in the same coordinates.
    """
    return np.clip(np.asarray(raw, dtype=np.float64) - np.asarray(neutral, dtype=np.float64), 0, 1)


def checked_blendshapes(values: ArrayLike, what: str = 'targets') -> NDArray[np.float32]:
    """(N, 52) float32 blendshape rows in canonical order, clipped to [0, 1].

    The one check every solver and network input goes through: ValueError naming `what` for a
    wrong shape or NaN/inf, so bad input never reaches an optimisation.
    """
    array = np.atleast_2d(np.asarray(values, dtype=np.float32))
    if array.ndim != 2 or array.shape[1] != NUM_BLENDSHAPES:
        raise ValueError(f'{what} must have shape (N, {NUM_BLENDSHAPES}), got {array.shape}')
    if not np.isfinite(array).all():
        raise ValueError(f'{what} contain NaN or inf')
    return np.clip(array, 0.0, 1.0)
