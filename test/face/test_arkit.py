"""ARKit names: canonical order and mapping by name from other tools' spellings."""

import csv

import numpy as np
import pytest

from face_retarget.face import arkit


def test_canonical_order():
    assert len(arkit.ARKIT_NAMES) == 52 == len(set(arkit.ARKIT_NAMES))
    assert arkit.ARKIT_NAMES[0] == 'eyeBlinkLeft'
    assert arkit.ARKIT_NAMES[17] == 'jawOpen'
    assert arkit.ARKIT_NAMES[-1] == 'tongueOut'


@pytest.mark.parametrize('spelling', ['jawOpen', 'JawOpen', 'JAWOPEN', 'jaw_open', ' jawopen '])
def test_case_insensitive_lookup(spelling):
    assert arkit.blendshape_index(spelling) == 17


def test_unknown_name_is_named():
    with pytest.raises(KeyError, match="'mouthSmile'"):
        arkit.blendshape_index('mouthSmile')


@pytest.mark.data
def test_livelink_csv_header_maps_by_name_not_position(shared):
    with open(shared / 'data/human-arkit/alex_rom_3.csv', newline='') as fh:
        header = next(csv.reader(fh))
    # The export puts JawRight before JawLeft and MouthRight before MouthLeft.
    assert header.index('JawRight') < header.index('JawLeft')
    mapping = arkit.column_indices(header)
    assert mapping[header.index('JawLeft')] == arkit.ARKIT_NAMES.index('jawLeft')
    assert mapping[header.index('JawRight')] == arkit.ARKIT_NAMES.index('jawRight')
    assert mapping[header.index('MouthLeft')] == arkit.ARKIT_NAMES.index('mouthLeft')
    assert sorted(mapping.values()) == list(range(52))
    with pytest.raises(KeyError, match='tongueOut'):
        arkit.column_indices([h for h in header if h != 'TongueOut'])


def test_mediapipe_categories_are_accepted_with_tongue_out_zero():
    # MediaPipe: alphabetical, a `_neutral` first, no tongueOut.
    names = arkit.MEDIAPIPE_NAMES
    assert len(names) == 52 and names[0] == '_neutral' and 'tongueOut' not in names
    assert names[1:4] == ('browDownLeft', 'browDownRight', 'browInnerUp')
    values = {n: (i + 1) / 100 for i, n in enumerate(names)}
    for vec in (arkit.from_mapping(values), arkit.from_mapping(values, require_all=False)):
        assert vec[arkit.blendshape_index('tongueOut')] == 0.0
        assert vec[arkit.blendshape_index('browDownLeft')] == values['browDownLeft']
        assert vec[arkit.blendshape_index('noseSneerRight')] == values['noseSneerRight']
    # Without MediaPipe's `_neutral` a missing tongueOut is still a gap, and so is any other
    # name missing from a MediaPipe frame.
    del values['_neutral']
    with pytest.raises(KeyError, match='missing blendshapes: tongueOut'):
        arkit.from_mapping(values)
    with pytest.raises(KeyError, match='missing blendshapes: jawOpen'):
        arkit.from_mapping({n: 0.1 for n in arkit.MEDIAPIPE_NAMES if n != 'jawOpen'})


def test_mapping_round_trip_and_rotations_ignored():
    vec = np.linspace(0, 1, 52)
    mapping = arkit.to_mapping(vec)
    mapping['HeadYaw'] = 0.3
    np.testing.assert_array_equal(arkit.from_mapping(mapping), vec)


def test_nan_value_is_kept_not_reported_missing():
    values = arkit.to_mapping(np.zeros(52))
    values['jawOpen'] = float('nan')
    vec = arkit.from_mapping(values)
    assert np.isnan(vec[17]) and np.isfinite(np.delete(vec, 17)).all()
