"""live.ingest: frame decoding (tcp_json lines, Live Link datagrams), the line splitter, the
client filter, the warning throttle and the answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from face_retarget.data.livelink import encode_livelink_packet, read_gesichter
from face_retarget.face import arkit
from face_retarget.live import ingest as ing

VALUES = np.linspace(0.0, 1.0, 52)


def frame_line(mapping, t=0.5) -> bytes:
    return json.dumps({'t': t, 'blendshapes': mapping}).encode()


def test_json_frame_round_trip_any_spelling_and_order():
    mapping = {n[0].upper() + n[1:]: float(v) for n, v in reversed(list(zip(arkit.ARKIT_NAMES, VALUES)))}
    mapping['HeadYaw'] = 0.3  # Live Link's head rotation: ignored, not an error
    frame = ing.decode_json_frame(frame_line(mapping, t=12.25))
    assert frame.t == 12.25
    np.testing.assert_allclose(frame.blendshapes, VALUES)
    again = ing.decode_json_frame(ing.encode_json_frame(3.0, VALUES).strip())
    np.testing.assert_allclose(again.blendshapes, VALUES)


def test_json_frame_clamps_small_overshoot():
    mapping = arkit.to_mapping(VALUES) | {'jawOpen': 1.05, 'mouthClose': -0.02}
    frame = ing.decode_json_frame(frame_line(mapping))
    assert frame.blendshapes[arkit.blendshape_index('jawOpen')] == 1.0
    assert frame.blendshapes[arkit.blendshape_index('mouthClose')] == 0.0


@pytest.mark.parametrize('line, reason, text', [
    (b'{"t": 1, "blendshapes": ', ing.NOT_JSON, 'not JSON'),
    (b'\xff\xfe', ing.NOT_JSON, 'not JSON'),
    (b'"a string"', ing.BAD_FRAME, 'expected a JSON object'),
    (b'{"blendshapes": {}}', ing.BAD_FRAME, '"t" must be a number'),
    (b'{"t": true, "blendshapes": {}}', ing.BAD_FRAME, '"t" must be a number'),
    (b'{"t": Infinity, "blendshapes": {}}', ing.NOT_FINITE, '"t" is inf'),
    (b'{"t": 1, "blendshapes": [1, 2]}', ing.BAD_FRAME, '"blendshapes" must be an object'),
])
def test_json_frame_structure_errors(line, reason, text):
    with pytest.raises(ing.IngestError) as err:
        ing.decode_json_frame(line)
    assert err.value.reason == reason and text in str(err.value)


@pytest.mark.parametrize('change, reason, text', [
    ({'mouthSmileLeft': 'big'}, ing.BAD_FRAME, "value of 'mouthSmileLeft' is not a number"),
    ({'mouthSmileLeft': float('nan')}, ing.NOT_FINITE, 'mouthSmileLeft is nan'),
    ({'tongueOut': float('-inf')}, ing.NOT_FINITE, 'tongueOut is -inf'),
    ({'browInnerUp': 1.5}, ing.OUT_OF_RANGE, 'browInnerUp is 1.5'),
    ({'browInnerUp': -0.5}, ing.OUT_OF_RANGE, 'browInnerUp is -0.5'),
    ({'smile': 0.5}, ing.UNKNOWN_NAME, "unknown ARKit blendshape name 'smile'"),
    ({'cheekPuff': None}, ing.BAD_FRAME, "value of 'cheekPuff' is not a number"),
])
def test_json_frame_value_errors(change, reason, text):
    with pytest.raises(ing.IngestError) as err:
        ing.decode_json_frame(frame_line(arkit.to_mapping(VALUES) | change))
    assert err.value.reason == reason and text in str(err.value)


def test_json_frame_missing_and_oversized():
    mapping = arkit.to_mapping(VALUES)
    del mapping['cheekPuff'], mapping['jawOpen']
    with pytest.raises(ing.IngestError, match='missing blendshapes: jawOpen, cheekPuff') as err:
        ing.decode_json_frame(frame_line(mapping))
    assert err.value.reason == ing.MISSING_NAME
    with pytest.raises(ing.IngestError, match='exceeds the limit of 100') as err:
        ing.decode_json_frame(frame_line(arkit.to_mapping(VALUES)), max_bytes=100)
    assert err.value.reason == ing.OVERSIZED


def test_line_splitter_handles_partial_and_oversized_lines():
    splitter = ing.LineSplitter(max_bytes=20)
    assert splitter.feed(b'{"a"') == []
    assert splitter.feed(b': 1}\r\n\n{"b": 2}\n') == [b'{"a": 1}', b'{"b": 2}']
    out = splitter.feed(b'x' * 50)           # no newline yet, already too long
    assert len(out) == 1 and out[0].reason == ing.OVERSIZED
    assert splitter.feed(b'y' * 50) == []    # still the same line: reported once
    assert splitter.feed(b'zz\n{"c": 3}\n') == [b'{"c": 3}']  # the stream recovers


@pytest.mark.data
def test_livelink_datagrams_from_the_capture(shared):
    packets = read_gesichter(shared / 'data' / 'livelink' / 'dao.gesichter')
    frames = [ing.decode_livelink_datagram(p) for p in packets]
    assert all(f is not None and f.blendshapes.shape == (52,) for f in frames)
    assert all(f.blendshapes.min() >= 0 and f.blendshapes.max() <= 1 for f in frames)
    assert frames[1].t > frames[0].t
    # A face-less packet (the app sends them) is no frame and no error.
    faceless = packets[0][:1 + 4 + 32 + 4 + len('LLV Default Device')]
    assert ing.decode_livelink_datagram(faceless) is None


def test_livelink_datagram_errors():
    packet = encode_livelink_packet(VALUES, frame=3)
    with pytest.raises(ing.IngestError, match='truncated packet') as err:
        ing.decode_livelink_datagram(packet[:-7])
    assert err.value.reason == ing.TRUNCATED
    with pytest.raises(ing.IngestError) as err:
        ing.decode_livelink_datagram(b'')
    assert err.value.reason == ing.TRUNCATED
    with pytest.raises(ing.IngestError, match='oversized') as err:
        ing.decode_livelink_datagram(packet + b'\0' * 5000)
    assert err.value.reason == ing.OVERSIZED
    with pytest.raises(ing.IngestError, match='jawOpen is 3') as err:
        bad = VALUES.copy()
        bad[arkit.blendshape_index('jawOpen')] = 3.0
        ing.decode_livelink_datagram(encode_livelink_packet(bad, frame=1))
    assert err.value.reason == ing.OUT_OF_RANGE
    nan = VALUES.copy()
    nan[0] = np.nan
    with pytest.raises(ing.IngestError, match='NaN'):
        ing.decode_livelink_datagram(encode_livelink_packet(nan, frame=1))


def test_client_filter():
    anyone = ing.ClientFilter([''])
    assert anyone.allows('203.0.113.9')
    only = ing.ClientFilter(['127.0.0.2', '10.1.0.0/16'])
    assert only.allows('127.0.0.2') and only.allows('10.1.200.3')
    assert not only.allows('127.0.0.1') and not only.allows('not an ip')
    with pytest.raises(ing.IngestError, match=r'127\.0\.0\.1 is not in allowed_clients'):
        only.check('127.0.0.1')
    with pytest.raises(ValueError, match=r"'10\.0\.0\.300' is not an IP"):
        ing.ClientFilter(['10.0.0.300'])


def test_warning_throttle_per_reason_with_counts():
    now = [0.0]
    throttle = ing.WarningThrottle(period=2.0, clock=lambda: now[0])
    assert throttle.message('a', 'first') == 'first'
    assert throttle.message('a', 'again') is None
    assert throttle.message('b', 'other kind') == 'other kind'
    assert throttle.message('a', 'again') is None
    now[0] = 2.5
    assert throttle.message('a', 'later') == 'later (2 more like this suppressed)'


def test_answers_are_json_lines():
    ok = json.loads(ing.encode_answer(1.5, [0.4, 254.6, 3]))
    assert ok == {'ack': 1.5, 'commands': [0, 255, 3]}
    refused = json.loads(ing.encode_answer(None, None, error='not JSON'))
    assert refused == {'ack': None, 'commands': None, 'error': 'not JSON'}


def test_decode_answers_keeps_a_partial_line_for_the_next_read():
    first, second = ing.encode_answer(1.0, [3, 4]), ing.encode_answer(2.0, None, note='wait')
    data = first + second
    answers, rest = ing.decode_answers(data[:len(first) + 5])
    assert answers == [{'ack': 1.0, 'commands': [3, 4]}] and rest == second[:5]
    answers, rest = ing.decode_answers(rest + data[len(first) + 5:])
    assert answers == [{'ack': 2.0, 'commands': None, 'note': 'wait'}] and rest == b''
    assert ing.decode_answers(b'') == ([], b'')


@pytest.mark.parametrize('line', [b'[' * 100000 + b']' * 100000, b'{"t": ' + b'9' * 5000 + b'}'])
def test_json_parser_failures_are_refused_as_not_json(line):
    # Found by fuzzing the node: deep nesting (RecursionError) and huge integers (ValueError).
    with pytest.raises(ing.IngestError) as err:
        ing.decode_json_frame(line, max_bytes=len(line) + 1)
    assert err.value.reason == 'not_json'
