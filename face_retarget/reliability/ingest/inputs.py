"""Malformed input for `blendshape_ingest`, generated from a seed: invalid by construction.

tcp_json lines (random bytes, truncated and oversized frames, wrong types, NaN/inf, values out
of range, missing and unknown names, deep nesting, integers too long to convert, bad UTF-8,
not an object) and Live Link datagrams (random bytes, truncated, non-finite, out of range, too
few values, trailing bytes, oversized, bad UTF-8, negative lengths). `attacks` sends
them; every one must be refused.
"""

from __future__ import annotations

import json

import numpy as np

from face_retarget.data.livelink import MAX_PACKET_BYTES, encode_livelink_packet
from face_retarget.face import arkit

MAX_FRAME_BYTES = 8192     # the node's max_frame_bytes in the fuzz: room for 4300-digit integers


def valid_shapes(rng: np.random.Generator) -> np.ndarray:
    """52 valid coefficients (4 decimals, so that a JSON round trip is exact in float32)."""
    return np.round(rng.uniform(0, 1, arkit.NUM_BLENDSHAPES), 4)


def _frame_dict(rng: np.random.Generator) -> dict:
    return {'t': float(rng.uniform(0, 1e6)), 'blendshapes': arkit.to_mapping(valid_shapes(rng))}


def _random_line(rng: np.random.Generator) -> bytes:
    line = rng.bytes(int(rng.integers(1, 400))).replace(b'\n', b'?')
    return line if line.strip() else b'x' + line


def malformed_json_line(rng: np.random.Generator) -> tuple[str, bytes]:
    """One invalid tcp_json line (no newline) and its kind."""
    kind = str(rng.choice([
        'random_bytes', 'truncated', 'wrong_type', 'non_finite', 'out_of_range', 'missing_names',
        'unknown_name', 'oversized', 'deep_nesting', 'huge_integer', 'bad_utf8', 'not_object',
    ]))
    frame = _frame_dict(rng)
    names = list(frame['blendshapes'])
    name = names[int(rng.integers(len(names)))]
    if kind == 'random_bytes':
        return kind, _random_line(rng)
    if kind == 'truncated':
        text = json.dumps(frame).encode()
        return kind, text[:int(rng.integers(1, len(text) - 1))]
    if kind == 'wrong_type':
        bad = [None, 'x', True, [1], {'a': 1}]
        choice = int(rng.integers(3))
        value = bad[int(rng.integers(len(bad)))]
        if choice == 0:
            frame['t'] = value if value is not None or rng.random() < 0.5 else 'now'
        elif choice == 1:
            frame['blendshapes'] = [0.1] * 52 if rng.random() < 0.5 else 'smile'
        else:
            frame['blendshapes'][name] = value
        return kind, json.dumps(frame).encode()
    if kind == 'non_finite':
        token = str(rng.choice(['NaN', 'Infinity', '-Infinity', '1e999']))
        if rng.random() < 0.2:
            frame['t'] = 12345.0
            return kind, json.dumps(frame).encode().replace(b'12345.0', token.encode())
        frame['blendshapes'][name] = 12345.0
        return kind, json.dumps(frame).encode().replace(b'12345.0', token.encode())
    if kind == 'out_of_range':
        frame['blendshapes'][name] = float(rng.choice([-5.0, 1.2, 3.0, 1e300, -1e300]))
        return kind, json.dumps(frame).encode()
    if kind == 'missing_names':
        for drop in rng.choice(names, size=int(rng.integers(1, 52)), replace=False):
            del frame['blendshapes'][drop]
        return kind, json.dumps(frame).encode()
    if kind == 'unknown_name':
        frame['blendshapes'][f'evil_{int(rng.integers(1_000_000))}'] = 0.5
        return kind, json.dumps(frame).encode()
    if kind == 'oversized':
        frame['padding'] = 'x' * int(rng.integers(MAX_FRAME_BYTES, 4 * MAX_FRAME_BYTES))
        return kind, json.dumps(frame).encode()
    if kind == 'deep_nesting':
        depth = int(rng.integers(1000, MAX_FRAME_BYTES // 2 - 1))
        return kind, b'[' * depth + b']' * depth
    if kind == 'huge_integer':
        digits = b'9' * int(rng.integers(4400, MAX_FRAME_BYTES - 200))
        return kind, b'{"t": ' + digits + b', "blendshapes": {}}'
    if kind == 'bad_utf8':
        text = json.dumps(frame).encode()
        cut = text.index(b'"', 2)
        return kind, text[:cut] + b'\xff\xfe' + text[cut:]
    value = [1, 2] if rng.random() < 0.5 else 'frame'
    return 'not_object', json.dumps(value).encode()


def malformed_datagram(rng: np.random.Generator) -> tuple[str, bytes]:
    """One invalid Live Link datagram and its kind."""
    kind = str(rng.choice(['random_bytes', 'truncated', 'non_finite', 'out_of_range',
                           'too_few_values', 'trailing_bytes', 'oversized', 'bad_utf8',
                           'negative_length']))
    shapes = valid_shapes(rng)
    if kind == 'random_bytes':
        return kind, rng.bytes(int(rng.integers(0, 2000)))
    if kind == 'non_finite':
        shapes[int(rng.integers(52))] = float(rng.choice([np.nan, np.inf, -np.inf]))
    if kind == 'out_of_range':
        shapes[int(rng.integers(52))] = float(rng.choice([-5.0, 1.2, 7.0, 1e30]))
    packet = encode_livelink_packet(shapes, frame=int(rng.integers(1 << 20)))
    header_end = len(packet) - 61 * 4
    if kind == 'truncated':
        # Anything shorter than the full packet (a cut right after the subject name is a valid
        # face-less packet, which the node rightly skips without publishing).
        cut = int(rng.integers(1, len(packet) - 1))
        return kind, packet[:cut]
    if kind == 'too_few_values':
        count = int(rng.integers(0, 52))
        head = bytearray(packet[:header_end])
        head[-1] = count
        return kind, bytes(head) + packet[header_end:header_end + 4 * count]
    if kind == 'trailing_bytes':
        return kind, packet + rng.bytes(int(rng.integers(1, 64)))
    if kind == 'oversized':
        return kind, packet + b'\0' * (MAX_PACKET_BYTES + int(rng.integers(1, 20000)))
    if kind == 'bad_utf8':
        data = bytearray(packet)
        data[5] = 0xff  # first byte of the device id
        return kind, bytes(data)
    if kind == 'negative_length':
        return kind, packet[:1] + (-int(rng.integers(1, 1 << 30))).to_bytes(4, 'big', signed=True) \
            + packet[5:]
    return kind, packet
