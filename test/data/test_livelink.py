"""Live Link Face CSV and UDP formats, on the real recordings in shared/."""

import struct
from pathlib import Path

import numpy as np
import pytest

from face_retarget.data.livelink import (
    LiveLinkFormatError,
    encode_livelink_packet,
    parse_livelink_packet,
    parse_timecode,
    read_gesichter,
    read_livelink_csv,
)
from face_retarget.face import arkit

TAKE = Path('data/human-arkit/alex_rom_3.csv')       # in the shared data
CAPTURE = Path('data/livelink/dao.gesichter')


def test_timecode():
    assert parse_timecode('13:13:04:31.652') == pytest.approx(13 * 3600 + 13 * 60 + 4 + 31.652 / 60)
    with pytest.raises(ValueError, match='HH:MM:SS:FF'):
        parse_timecode('13:13:04')


@pytest.mark.data
def test_real_take_parses_by_name(shared):
    rec = read_livelink_csv(shared / TAKE)
    assert rec.blendshapes.shape[1] == 52
    assert rec.blendshapes.shape[0] > 3500
    assert rec.times[0] == 0 and (np.diff(rec.times) > 0).all()   # repeats dropped
    # Row 1 of the file: JawRight column (before JawLeft) holds 0.0185..., JawLeft 0.0.
    first = rec.blendshapes[0]
    assert first[arkit.blendshape_index('jawRight')] == pytest.approx(0.0185036063)
    assert first[arkit.blendshape_index('jawLeft')] == 0.0
    assert first[arkit.blendshape_index('eyeBlinkLeft')] == pytest.approx(0.1236470118)


def _write_take(shared, tmp_path, mutate):
    lines = (shared / TAKE).read_text().splitlines()[:6]
    lines = mutate(lines)
    path = tmp_path / 'take.csv'
    path.write_text('\n'.join(lines) + '\n')
    return path


@pytest.mark.data
def test_missing_column_is_named(shared, tmp_path):
    def drop_jaw_open(lines):
        out = []
        for line in lines:
            cells = line.split(',')
            col = lines[0].split(',').index('JawOpen')
            out.append(','.join(cells[:col] + cells[col + 1:]))
        return out
    with pytest.raises(LiveLinkFormatError, match='missing blendshape columns: jawOpen'):
        read_livelink_csv(_write_take(shared, tmp_path, drop_jaw_open))


@pytest.mark.data
def test_non_numeric_cell_is_located(shared, tmp_path):
    def corrupt(lines):
        cells = lines[3].split(',')
        cells[5] = 'abc'
        lines[3] = ','.join(cells)
        return lines
    with pytest.raises(LiveLinkFormatError, match=r"line 4, column EyeLookOutLeft: not a number: 'abc'"):
        read_livelink_csv(_write_take(shared, tmp_path, corrupt))


@pytest.mark.data
def test_header_case_variants(shared, tmp_path):
    def lower(lines):
        lines[0] = lines[0].replace('BlendShapeCount', 'BlendshapeCount').lower()
        return lines
    assert read_livelink_csv(_write_take(shared, tmp_path, lower)).blendshapes.shape == (5, 52)


def test_empty_and_missing_files(tmp_path):
    (tmp_path / 'empty.csv').write_text('')
    with pytest.raises(LiveLinkFormatError, match='empty file'):
        read_livelink_csv(tmp_path / 'empty.csv')
    with pytest.raises(LiveLinkFormatError, match='cannot read'):
        read_livelink_csv(tmp_path / 'nope.csv')


@pytest.mark.data
def test_real_udp_capture_with_32_byte_id(shared):
    packets = read_gesichter(shared / CAPTURE)
    assert len(packets) == 180
    faces = [parse_livelink_packet(p) for p in packets]
    assert all(f.has_face for f in faces)
    first = faces[0]
    assert first.device_id == 'DEADC0DE-1337-1337-1337-CAFEBABE'
    assert first.subject == 'LLV Default Device'
    assert first.fps_numerator == 60
    assert first.values.shape == (61,)
    shapes = np.stack([f.blendshapes for f in faces])
    assert shapes.min() >= 0 and shapes.max() <= 1
    assert shapes.std(axis=0).max() > 0.01       # a real face moving, not a misaligned read


def test_packet_round_trip_and_faceless_packet():
    values = np.linspace(0, 1.05, 52)
    packet = parse_livelink_packet(encode_livelink_packet(values, frame=42, subject='me'))
    np.testing.assert_allclose(packet.blendshapes, np.clip(values, 0, 1), atol=1e-6)
    assert packet.frame == 42 and packet.subject == 'me'
    dev, subj = b'x' * 36, b'phone'
    short = b'\x06' + struct.pack('>i', 36) + dev + struct.pack('>i', 5) + subj
    assert not parse_livelink_packet(short).has_face


@pytest.mark.parametrize('cut', [0, 1, 3, 20, 60, 100, 319])
@pytest.mark.data
def test_truncated_packets_are_refused(cut, shared):
    data = read_gesichter(shared / CAPTURE)[0]
    with pytest.raises(LiveLinkFormatError):
        parse_livelink_packet(data[:cut])


def test_nan_and_oversized_packets_are_refused():
    values = np.zeros(52)
    values[3] = np.nan
    with pytest.raises(LiveLinkFormatError, match='NaN'):
        parse_livelink_packet(encode_livelink_packet(values, frame=1))
    with pytest.raises(LiveLinkFormatError, match='oversized'):
        parse_livelink_packet(b'\x06' + b'\x00' * 5000)


@pytest.mark.data
def test_read_take_tells_a_capture_from_a_csv_export(shared, tmp_path):
    from face_retarget.data.livelink import read_livelink_csv, read_take, recording_from_capture

    capture = read_take(shared / CAPTURE)
    np.testing.assert_array_equal(capture.blendshapes,
                                  recording_from_capture(shared / CAPTURE).blendshapes)
    csv_take = shared / 'data' / 'human-arkit' / 'alex_rom_3.csv'
    np.testing.assert_array_equal(read_take(csv_take).blendshapes,
                                  read_livelink_csv(csv_take).blendshapes)
    with pytest.raises(LiveLinkFormatError, match=r'nope\.csv: cannot read'):
        read_take(tmp_path / 'nope.csv')
