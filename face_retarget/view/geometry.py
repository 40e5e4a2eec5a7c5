"""A (52,) ARKit blendshape vector -> a 2D face: brows, eyes, nose, cheeks, mouth, jaw.

Deterministic and cartoon-like: each shape moves the parts its name says, by an amount
proportional to its value, and left and right shapes move their own side only (the person's
left is drawn on the canvas's right, as in a photograph). Which part each group moves:

=======================================  ===============================================
shapes                                   parts
=======================================  ===============================================
eyeBlink, eyeWide (per side)             that eye's upper lid and opening (pupil covered)
eyeSquint (per side)                     that eye's lower lid and opening
eyeLookDown/In/Out/Up (per side)         that eye's pupil
browInnerUp                              both brows' inner ends
browOuterUp, browDown (per side)         that brow
jawOpen, jawLeft, jawRight, jawForward   the jaw line (head outline) and the lower lip
mouth* (per side where named so)         the lips, the mouth opening, the dimples
cheekPuff, cheekSquint (per side)        the cheeks
noseSneer (per side)                     that nostril and its wrinkle lines
tongueOut                                the tongue
=======================================  ===============================================
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from face_retarget.face.arkit import ARKIT_NAMES, NUM_BLENDSHAPES
from face_retarget.view.parts import FaceGeometry, Part, Points

SKIN = '#f1cfb4'
OUTLINE = '#6b4a3a'
BROW = '#4a3024'
EYE_WHITE = '#ffffff'
IRIS = '#3b5f7d'
LIP = '#c4666a'
LIP_LINE = '#8e3f45'
MOUTH_INSIDE = '#4d1b1e'
TONGUE = '#e3868a'
CHEEK = '#e79a9a'

CENTRE_X = 100.0
EYE_Y = 100.0
EYE_OFFSET = 34.0          # eye centres at CENTRE_X -/+ this
EYE_HALF_WIDTH = 17.0
MOUTH_Y = 172.0
MOUTH_HALF_WIDTH = 24.0
HEAD_CENTRE = (100.0, 118.0)
HEAD_RADII = (80.0, 96.0)

SIDES = (('left', 'Left', 1.0), ('right', 'Right', -1.0))   # part suffix, ARKit suffix, +x outward


def checked_face_vector(blendshapes: Sequence[float] | npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The (52,) vector a face is drawn from, clipped to [0, 1]; ValueError saying what is wrong."""
    array = np.asarray(blendshapes, dtype=np.float64)
    if array.shape != (NUM_BLENDSHAPES,):
        raise ValueError(f'a face needs {NUM_BLENDSHAPES} blendshapes in canonical ARKit order, '
                         f'got an array of shape {array.shape}')
    bad = ~np.isfinite(array)
    if bad.any():
        names = ', '.join(ARKIT_NAMES[i] for i in np.flatnonzero(bad)[:5])
        raise ValueError(f'blendshapes contain NaN or inf ({names})')
    return np.clip(array, 0.0, 1.0)


def catmull_rom(control: Points, samples: int = 8) -> Points:
    """A smooth curve through the control points (uniform Catmull-Rom), `samples` per segment."""
    padded = np.vstack([control[:1], control, control[-1:]])
    t = np.linspace(0.0, 1.0, samples, endpoint=False)[:, None]
    pieces = []
    for i in range(1, padded.shape[0] - 2):
        p0, p1, p2, p3 = padded[i - 1], padded[i], padded[i + 1], padded[i + 2]
        pieces.append(0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                             + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3))
    pieces.append(control[-1:])
    return np.vstack(pieces)


def ellipse(cx: float, cy: float, rx: float, ry: float, count: int = 32) -> Points:
    """Points of an ellipse centred at (cx, cy)."""
    angle = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([cx + rx * np.cos(angle), cy + ry * np.sin(angle)])


class _Shapes:
    """Named access to a checked vector: shapes['jawOpen'], shapes.side('eyeBlink', 'Left')."""

    def __init__(self, vector: npt.NDArray[np.float64]) -> None:
        self._values = dict(zip(ARKIT_NAMES, vector.tolist()))

    def __getitem__(self, name: str) -> float:
        return float(self._values[name])

    def side(self, stem: str, suffix: str) -> float:
        return self[stem + suffix]


def _head(s: _Shapes) -> tuple[Part, tuple[float, float]]:
    """The head outline; its lower half is the jaw line, moved by the jaw shapes."""
    (cx, cy), (rx, ry) = HEAD_CENTRE, HEAD_RADII
    outline = ellipse(cx, cy, rx, ry, count=72)
    below = np.clip((outline[:, 1] - cy) / ry, 0.0, 1.0) ** 2    # 0 at the temples, 1 at the chin
    drop = 16.0 * s['jawOpen'] + 4.0 * s['jawForward']
    outline[:, 1] += drop * below ** 1.5
    outline[:, 0] += 10.0 * (s['jawLeft'] - s['jawRight']) * below
    chin = outline[int(np.argmax(outline[:, 1]))]
    return Part('head', outline, True, fill=SKIN, stroke=OUTLINE, width=1.6), (float(chin[0]), float(chin[1]))


def _eye(s: _Shapes, name: str, suffix: str, outward: float) -> list[Part]:
    cx = CENTRE_X + outward * EYE_OFFSET
    blink, wide = s.side('eyeBlink', suffix), s.side('eyeWide', suffix)
    up = 10.0 * (1.0 + 0.5 * wide)                      # upper lid apex above the centre
    low = 6.0 * (1.0 - 0.6 * s.side('eyeSquint', suffix))  # lower lid apex below it
    upper_apex = EYE_Y - up + blink * (up + low)        # a full blink meets the lower lid
    x = np.linspace(cx - EYE_HALF_WIDTH, cx + EYE_HALF_WIDTH, 25)
    bulge = 1.0 - ((x - cx) / EYE_HALF_WIDTH) ** 2
    upper = np.column_stack([x, EYE_Y + (upper_apex - EYE_Y) * bulge])
    lower = np.column_stack([x, EYE_Y + low * bulge])
    # Looking in is toward the nose: -outward.
    look_x = 7.0 * (s.side('eyeLookOut', suffix) - s.side('eyeLookIn', suffix)) * outward
    look_y = 5.0 * (s.side('eyeLookDown', suffix) - s.side('eyeLookUp', suffix))
    pupil = ellipse(cx + look_x, EYE_Y + look_y, 5.5, 5.5, count=24)
    # What the lids cover is not drawn: the pupil is clipped to the opening.
    pupil[:, 0] = np.clip(pupil[:, 0], cx - EYE_HALF_WIDTH, cx + EYE_HALF_WIDTH)
    pupil_bulge = 1.0 - ((pupil[:, 0] - cx) / EYE_HALF_WIDTH) ** 2
    pupil[:, 1] = np.clip(pupil[:, 1], EYE_Y + (upper_apex - EYE_Y) * pupil_bulge,
                          np.maximum(EYE_Y + (upper_apex - EYE_Y) * pupil_bulge,
                                     EYE_Y + low * pupil_bulge))
    return [
        Part(f'eye_{name}', np.vstack([upper, lower[::-1]]), True, fill=EYE_WHITE, stroke=OUTLINE,
             width=0.6),
        Part(f'pupil_{name}', pupil, True, fill=IRIS),
        Part(f'upper_lid_{name}', upper, False, stroke=OUTLINE, width=2.2),
        Part(f'lower_lid_{name}', lower, False, stroke=OUTLINE, width=0.9),
    ]


def _brow(s: _Shapes, name: str, suffix: str, outward: float) -> Part:
    cx = CENTRE_X + outward * EYE_OFFSET
    down = s.side('browDown', suffix)
    inner_lift = -12.0 * s['browInnerUp'] + 7.0 * down
    outer_lift = -10.0 * s.side('browOuterUp', suffix) + 4.0 * down
    t = np.linspace(0.0, 1.0, 5)                         # inner end -> outer end
    x = cx + outward * (-14.0 - 3.0 * down + t * (34.0 + 3.0 * down))
    arch = np.array([80.0, 77.0, 75.5, 77.0, 81.0])
    y = arch + (1.0 - t) * inner_lift + t * outer_lift
    return Part(f'brow_{name}', catmull_rom(np.column_stack([x, y])), False, stroke=BROW, width=4.5)


def _nose(s: _Shapes) -> list[Part]:
    bridge = np.array([[98.0, 104.0], [96.5, 126.0], [93.0, 139.0], [100.0, 145.0], [107.0, 139.0]])
    parts = [Part('nose', catmull_rom(bridge), False, stroke=OUTLINE, width=1.3)]
    for name, suffix, outward in SIDES:
        sneer = s.side('noseSneer', suffix)
        base = np.array([[104.0, 145.0], [110.5, 143.5], [112.0, 138.0]])
        base[:, 0] = CENTRE_X + outward * (base[:, 0] - CENTRE_X + 2.0 * sneer)
        base[:, 1] -= 5.0 * sneer
        parts.append(Part(f'nostril_{name}', catmull_rom(base), False, stroke=OUTLINE, width=1.3))
        wrinkle = np.array([[104.0, 117.0], [109.0, 121.0], [105.0, 124.0], [110.0, 128.0]])
        wrinkle[:, 0] = CENTRE_X + outward * (wrinkle[:, 0] - CENTRE_X)
        parts.append(Part(f'nose_wrinkle_{name}', wrinkle, False, stroke=OUTLINE, width=0.9,
                          alpha=sneer))
    return parts


def _cheek(s: _Shapes, name: str, suffix: str, outward: float) -> Part:
    puff, squint = s['cheekPuff'], s.side('cheekSquint', suffix)
    cx = CENTRE_X + outward * (50.0 + 5.0 * puff)
    rx, ry = 13.0 * (1.0 + 0.5 * puff), 8.0 * (1.0 + 0.35 * puff) * (1.0 - 0.2 * squint)
    return Part(f'cheek_{name}', ellipse(cx, 136.0 - 6.0 * squint, rx, ry), True, fill=CHEEK,
                alpha=0.45)


def _mouth(s: _Shapes) -> tuple[list[Part], dict[str, tuple[float, float]]]:
    cx = CENTRE_X + 8.0 * (s['mouthLeft'] - s['mouthRight'])
    jaw_dx = 0.6 * 10.0 * (s['jawLeft'] - s['jawRight'])     # the lower lip rides on the jaw
    pucker, funnel, close = s['mouthPucker'], s['mouthFunnel'], s['mouthClose']
    fullness = (1.0 + 0.6 * pucker + 0.3 * funnel) * (1.0 - 0.15 * close)
    gap = 20.0 * s['jawOpen'] * (1.0 - 0.9 * close)          # mouthClose: lips meet, jaw open
    corners, sides = {}, {}
    for name, suffix, outward in SIDES:
        smile, frown = s.side('mouthSmile', suffix), s.side('mouthFrown', suffix)
        stretch, dimple = s.side('mouthStretch', suffix), s.side('mouthDimple', suffix)
        half = MOUTH_HALF_WIDTH * (1.0 + 0.22 * smile + 0.35 * stretch + 0.1 * dimple
                                   - 0.4 * pucker - 0.3 * funnel)
        corners[name] = (cx + outward * half, MOUTH_Y - 10.0 * smile + 7.0 * frown + 2.0 * stretch
                         - 1.0 * dimple)
        press = s.side('mouthPress', suffix)
        sides[name] = {
            'x': cx + outward * 0.5 * half,
            'upper_inner': -6.0 * s.side('mouthUpperUp', suffix) - 1.0 * s['mouthShrugUpper']
            - 2.0 * funnel,
            'lower_inner': 0.75 * gap + 7.0 * s.side('mouthLowerDown', suffix) + 3.0 * funnel,
            'upper_thick': 6.0 * fullness * (1.0 - 0.7 * s['mouthRollUpper']) * (1.0 - 0.5 * press),
            'lower_thick': (7.0 * fullness * (1.0 - 0.7 * s['mouthRollLower']) * (1.0 - 0.5 * press)
                            + 2.0 * s['jawForward']),
        }
    left, right = sides['left'], sides['right']
    centre = {
        'x': cx,
        'upper_inner': (0.5 * (left['upper_inner'] + right['upper_inner'])
                        - 1.0 * s['mouthShrugUpper'] - 1.0 * funnel),
        'lower_inner': gap + 0.5 * (left['lower_inner'] - 0.75 * gap + right['lower_inner']
                                    - 0.75 * gap) + 2.0 * funnel,
        'upper_thick': 0.5 * (left['upper_thick'] + right['upper_thick']),
        'lower_thick': 0.5 * (left['lower_thick'] + right['lower_thick']),
    }
    shrug_lower = 3.0 * s['mouthShrugLower']                 # the chin pushes the lower lip up
    curves: dict[str, list[tuple[float, float]]] = {k: [] for k in ('uo', 'ui', 'li', 'lo')}
    for point in (right, centre, left):
        upper_inner = MOUTH_Y + point['upper_inner']
        lower_inner = max(upper_inner, MOUTH_Y + point['lower_inner'] - shrug_lower)
        lower_outer = max(MOUTH_Y + point['lower_inner'] + point['lower_thick'] - shrug_lower,
                          lower_inner + 2.0)
        curves['uo'].append((point['x'], upper_inner - point['upper_thick']))
        curves['ui'].append((point['x'], upper_inner))
        curves['li'].append((point['x'] + jaw_dx, lower_inner))
        curves['lo'].append((point['x'] + jaw_dx, lower_outer))
    sampled = {k: catmull_rom(np.array([corners['right'], *v, corners['left']]))
               for k, v in curves.items()}
    parts = [
        Part('mouth_opening', np.vstack([sampled['ui'], sampled['li'][::-1]]), True,
             fill=MOUTH_INSIDE),
        Part('upper_lip', np.vstack([sampled['uo'], sampled['ui'][::-1]]), True, fill=LIP,
             stroke=LIP_LINE, width=0.8),
        Part('lower_lip', np.vstack([sampled['li'], sampled['lo'][::-1]]), True, fill=LIP,
             stroke=LIP_LINE, width=0.8),
    ]
    tongue = s['tongueOut']
    tip_y = curves['li'][1][1]
    parts.append(Part('tongue', ellipse(cx + jaw_dx, tip_y + 3.0 + 7.0 * tongue, 9.0,
                                        3.0 + 6.0 * tongue), True, fill=TONGUE,
                      stroke=LIP_LINE, width=0.6, alpha=min(1.0, 4.0 * tongue)))
    for name, suffix, outward in SIDES:
        x, y = corners[name]
        arc = np.array([[x + outward * 3.0, y - 4.5], [x + outward * 5.0, y], [x + outward * 3.0, y + 4.5]])
        parts.append(Part(f'dimple_{name}', catmull_rom(arc, 4), False, stroke=OUTLINE, width=1.0,
                          alpha=s.side('mouthDimple', suffix)))
    anchors = {'mouth_corner_left': corners['left'], 'mouth_corner_right': corners['right'],
               'upper_lip_centre': curves['ui'][1], 'lower_lip_centre': curves['li'][1]}
    return parts, anchors


def face_geometry(blendshapes: Sequence[float] | npt.ArrayLike) -> FaceGeometry:
    """The face for one calibrated blendshape vector (52 values, canonical ARKit order).

    ValueError for a wrong length or NaN/inf; values outside [0, 1] are clipped.
    """
    s = _Shapes(checked_face_vector(blendshapes))
    head, chin = _head(s)
    parts = [head]
    parts += [_cheek(s, name, suffix, outward) for name, suffix, outward in SIDES]
    for name, suffix, outward in SIDES:
        parts += _eye(s, name, suffix, outward)
        parts.append(_brow(s, name, suffix, outward))
    parts += _nose(s)
    mouth, anchors = _mouth(s)
    parts += mouth
    anchors['chin'] = chin
    return FaceGeometry(tuple(parts), anchors)
