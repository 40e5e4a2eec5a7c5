"""The face renderer: each shape moves the parts it names and only those; bad input refused."""

from __future__ import annotations

import numpy as np
import pytest

from face_retarget.face.arkit import ARKIT_NAMES, NUM_BLENDSHAPES, blendshape_index
from face_retarget.view import face_geometry

EYE = {'eye_{s}', 'upper_lid_{s}'}
MOUTH = {'upper_lip', 'lower_lip', 'mouth_opening'}
# shape -> (parts it must move, parts it may move as well). {s}: the shape's own side.
EXPECTED: dict[str, tuple[set[str], set[str]]] = {
    'eyeBlink{S}': (EYE, {'pupil_{s}'}),
    'eyeWide{S}': (EYE, {'pupil_{s}'}),
    'eyeSquint{S}': ({'eye_{s}', 'lower_lid_{s}'}, {'pupil_{s}'}),
    'eyeLookDown{S}': ({'pupil_{s}'}, set()),
    'eyeLookUp{S}': ({'pupil_{s}'}, set()),
    'eyeLookIn{S}': ({'pupil_{s}'}, set()),
    'eyeLookOut{S}': ({'pupil_{s}'}, set()),
    'browInnerUp': ({'brow_left', 'brow_right'}, set()),
    'browOuterUp{S}': ({'brow_{s}'}, set()),
    'browDown{S}': ({'brow_{s}'}, set()),
    'jawOpen': ({'head', 'lower_lip', 'mouth_opening'}, set()),
    'jawLeft': ({'head', 'lower_lip'}, {'mouth_opening'}),
    'jawRight': ({'head', 'lower_lip'}, {'mouth_opening'}),
    'jawForward': ({'head', 'lower_lip'}, set()),
    'mouthClose': ({'upper_lip', 'lower_lip'}, {'mouth_opening'}),
    'mouthFunnel': (MOUTH, set()),
    'mouthPucker': (MOUTH, set()),
    'mouthLeft': (MOUTH, set()),
    'mouthRight': (MOUTH, set()),
    'mouthSmile{S}': (MOUTH, set()),
    'mouthFrown{S}': (MOUTH, set()),
    'mouthStretch{S}': (MOUTH, set()),
    'mouthDimple{S}': (MOUTH | {'dimple_{s}'}, set()),
    'mouthPress{S}': ({'upper_lip', 'lower_lip'}, {'mouth_opening'}),
    'mouthRollUpper': ({'upper_lip'}, set()),
    'mouthRollLower': ({'lower_lip'}, set()),
    'mouthShrugUpper': ({'upper_lip', 'mouth_opening'}, set()),
    'mouthShrugLower': ({'lower_lip'}, {'mouth_opening'}),
    'mouthUpperUp{S}': ({'upper_lip', 'mouth_opening'}, set()),
    'mouthLowerDown{S}': ({'lower_lip', 'mouth_opening'}, set()),
    'cheekPuff': ({'cheek_left', 'cheek_right'}, set()),
    'cheekSquint{S}': ({'cheek_{s}'}, set()),
    'noseSneer{S}': ({'nostril_{s}', 'nose_wrinkle_{s}'}, set()),
    'tongueOut': ({'tongue'}, set()),
}


def _cases() -> list[tuple[str, set[str], set[str]]]:
    cases = []
    for pattern, (must, may) in EXPECTED.items():
        sides = [('Left', 'left'), ('Right', 'right')] if '{S}' in pattern else [('', '')]
        for suffix, side in sides:
            cases.append((pattern.replace('{S}', suffix), {p.replace('{s}', side) for p in must},
                          {p.replace('{s}', side) for p in may}))
    return cases


CASES = _cases()


def shape(name: str, value: float = 1.0, base: np.ndarray | None = None) -> np.ndarray:
    vector = np.zeros(NUM_BLENDSHAPES) if base is None else base.copy()
    vector[blendshape_index(name)] = value
    return vector


def test_every_blendshape_has_a_case() -> None:
    assert sorted(name for name, _, _ in CASES) == sorted(ARKIT_NAMES)


@pytest.mark.parametrize(('name', 'must', 'may'), CASES, ids=[c[0] for c in CASES])
def test_a_shape_moves_its_parts_and_only_those(name: str, must: set[str], may: set[str]) -> None:
    neutral = face_geometry(np.zeros(NUM_BLENDSHAPES))
    moved = neutral.changed_parts(face_geometry(shape(name)))
    assert must <= moved, f'{name} should move {sorted(must - moved)}'
    assert moved <= must | may, f'{name} also moved {sorted(moved - must - may)}'


@pytest.mark.parametrize('name', [n for n in ARKIT_NAMES if n.endswith(('Left', 'Right'))])
def test_one_sided_shapes_leave_the_other_side_alone(name: str) -> None:
    other = 'right' if name.endswith('Left') else 'left'
    moved = face_geometry(np.zeros(NUM_BLENDSHAPES)).changed_parts(face_geometry(shape(name)))
    assert not {p for p in moved if p.endswith('_' + other)}
    if name.startswith(('mouthSmile', 'mouthFrown', 'mouthStretch', 'mouthDimple')):
        neutral = face_geometry(np.zeros(NUM_BLENDSHAPES)).anchors
        after = face_geometry(shape(name)).anchors
        own = 'left' if other == 'right' else 'right'
        assert after[f'mouth_corner_{own}'] != neutral[f'mouth_corner_{own}']
        assert after[f'mouth_corner_{other}'] == neutral[f'mouth_corner_{other}']


def test_directions_are_the_ones_named() -> None:
    neutral = face_geometry(np.zeros(NUM_BLENDSHAPES))
    smile = face_geometry(shape('mouthSmileLeft')).anchors['mouth_corner_left']
    frown = face_geometry(shape('mouthFrownLeft')).anchors['mouth_corner_left']
    corner = neutral.anchors['mouth_corner_left']
    assert smile[1] < corner[1] < frown[1]          # y grows downward: a smile lifts the corner
    assert corner[0] > 100.0                         # the person's left is drawn on the right
    opened = face_geometry(shape('jawOpen'))
    assert opened.anchors['chin'][1] > neutral.anchors['chin'][1] + 10
    gap = opened.anchors['lower_lip_centre'][1] - opened.anchors['upper_lip_centre'][1]
    assert gap > 15
    closed = face_geometry(shape('mouthClose', base=shape('jawOpen')))
    assert closed.anchors['lower_lip_centre'][1] - closed.anchors['upper_lip_centre'][1] < 0.2 * gap
    # Looking in is toward the nose for both eyes.
    def pupil_x(name: str, side: str) -> float:
        return float(face_geometry(shape(name)).part(f'pupil_{side}').points[:, 0].mean())
    assert pupil_x('eyeLookInLeft', 'left') < pupil_x('eyeLookOutLeft', 'left')
    assert pupil_x('eyeLookInRight', 'right') > pupil_x('eyeLookOutRight', 'right')


def test_a_full_blink_closes_the_eye() -> None:
    eye = face_geometry(shape('eyeBlinkLeft')).part('eye_left').points
    x, y = eye[:, 0], eye[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    assert area < 1e-6
    assert np.ptp(face_geometry(shape("eyeBlinkLeft")).part("eye_right").points[:, 1]) > 10


def test_deterministic_and_part_list_fixed() -> None:
    rng = np.random.default_rng(3)
    vector = rng.random(NUM_BLENDSHAPES)
    a, b = face_geometry(vector), face_geometry(vector.copy())
    assert a.changed_parts(b, tolerance=0.0) == set()
    assert a.names() == face_geometry(np.zeros(NUM_BLENDSHAPES)).names()
    assert a.anchors == b.anchors


def test_values_outside_the_unit_range_are_clipped() -> None:
    assert not face_geometry(shape('jawOpen', 1.7)).changed_parts(face_geometry(shape('jawOpen')))
    assert not face_geometry(shape('jawOpen', -0.3)).changed_parts(
        face_geometry(np.zeros(NUM_BLENDSHAPES)))


@pytest.mark.parametrize(('values', 'message'), [
    (np.zeros(51), r'52 blendshapes.*shape \(51,\)'),
    (np.zeros((2, 52)), r'shape \(2, 52\)'),
    (shape('jawOpen', np.nan), r'NaN or inf \(jawOpen\)'),
    (shape('eyeBlinkLeft', np.inf), r'NaN or inf \(eyeBlinkLeft\)'),
])
def test_bad_input_is_refused(values: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        face_geometry(values)


def test_unknown_part_names_the_parts() -> None:
    with pytest.raises(KeyError, match='upper_lip'):
        face_geometry(np.zeros(NUM_BLENDSHAPES)).part('moustache')


def test_the_regions_hold_what_they_name() -> None:
    from face_retarget.view import EYES_REGION, MOUTH_REGION

    widest = {'mouthSmileLeft': 1, 'mouthStretchLeft': 1, 'mouthDimpleLeft': 1, 'mouthLeft': 1,
              'mouthSmileRight': 1, 'mouthStretchRight': 1, 'jawOpen': 1, 'jawForward': 1,
              'mouthLowerDownLeft': 1, 'mouthFunnel': 0.0, 'tongueOut': 1, 'browInnerUp': 1,
              'browOuterUpLeft': 1, 'eyeWideLeft': 1}
    vector = np.zeros(NUM_BLENDSHAPES)
    for name, value in widest.items():
        vector[blendshape_index(name)] = value
    face = face_geometry(vector)

    def inside(part: str, box: tuple[float, float, float, float]) -> bool:
        pts = face.part(part).points
        return bool((pts[:, 0] >= box[0]).all() and (pts[:, 0] <= box[2]).all()
                    and (pts[:, 1] >= box[1]).all() and (pts[:, 1] <= box[3]).all())
    for part in ('upper_lip', 'lower_lip', 'mouth_opening', 'tongue'):
        assert inside(part, MOUTH_REGION), part
    for part in ('brow_left', 'brow_right', 'eye_left', 'eye_right'):
        assert inside(part, EYES_REGION), part
