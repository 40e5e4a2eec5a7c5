"""Decoding and validating blendshape frames from phones, without ROS.

Two wire formats reach `blendshape_ingest`:

* ``tcp_json``: newline-delimited JSON frames ``{"t": seconds, "blendshapes": {name: value}}``
  (the paper's own app; a connection's first frame may carry ``"token"``, `live.tokens`);
  each is answered with one JSON line ``{"ack": t, "commands": [...]}``,
  or ``"commands": null`` plus ``"error"`` when the frame was refused.
* ``livelink_udp``: Live Link Face datagrams (`data.livelink`).

Every rejection is an `IngestError` whose `reason` is a short stable key (used to rate-limit
warnings per kind of problem) and whose message says exactly what was wrong.
"""

from __future__ import annotations

import ipaddress
import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from face_retarget.data.livelink import LiveLinkFormatError, parse_livelink_packet
from face_retarget.face import arkit

MAX_FRAME_BYTES = 16384       # a full ARKit frame as JSON is ~2 kB; far more is not a frame
RANGE_TOLERANCE = 0.1         # ARKit sends up to ~1.05; beyond [-tol, 1 + tol] is garbage

# Rejection reasons (keys for per-reason warning throttling and for tests).
NOT_JSON = 'not_json'
BAD_FRAME = 'bad_frame'
UNKNOWN_NAME = 'unknown_name'
MISSING_NAME = 'missing_name'
NOT_FINITE = 'not_finite'
OUT_OF_RANGE = 'out_of_range'
OVERSIZED = 'oversized'
TRUNCATED = 'truncated'
BAD_PACKET = 'bad_packet'
NOT_ALLOWED = 'not_allowed'


class IngestError(ValueError):
    """A frame that was refused; `reason` is one of the keys above."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Frame:
    """One accepted frame: sender time (s) and 52 raw blendshapes in [0, 1], canonical order."""

    t: float
    blendshapes: np.ndarray


def _check_values(values: np.ndarray, names: Iterable[str]) -> np.ndarray:
    """Finite and within tolerance of [0, 1]; returns the values clamped to [0, 1]."""
    names = list(names)
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise IngestError(NOT_FINITE, f'{names[i]} is {values[i]} (NaN or inf)')
    outside = (values < -RANGE_TOLERANCE) | (values > 1.0 + RANGE_TOLERANCE)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise IngestError(
            OUT_OF_RANGE, f'{names[i]} is {values[i]:g}, outside [0, 1] (tolerance {RANGE_TOLERANCE})'
        )
    clamped: np.ndarray = np.clip(values, 0.0, 1.0)
    return clamped


def decode_json_frame(line: bytes | str, max_bytes: int = MAX_FRAME_BYTES) -> Frame:
    """Decode one ``tcp_json`` frame; raises IngestError saying why it was refused."""
    if len(line) > max_bytes:
        raise IngestError(OVERSIZED, f'frame of {len(line)} bytes exceeds the limit of {max_bytes}')
    try:
        text = line.decode('utf-8') if isinstance(line, bytes) else line
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        # Besides JSONDecodeError and UnicodeDecodeError (both ValueErrors), found by fuzzing:
        # deep nesting raises RecursionError and integers over 4300 digits a plain ValueError.
        raise IngestError(NOT_JSON, f'not JSON: {str(exc)[:100]}') from None
    if not isinstance(data, dict):
        raise IngestError(BAD_FRAME, f'expected a JSON object, got {type(data).__name__}')
    t = data.get('t')
    if isinstance(t, bool) or not isinstance(t, (int, float)):
        raise IngestError(BAD_FRAME, f'"t" must be a number of seconds, got {t!r}')
    if not math.isfinite(t):
        raise IngestError(NOT_FINITE, f'"t" is {t} (NaN or inf)')
    shapes = data.get('blendshapes')
    if not isinstance(shapes, dict):
        raise IngestError(BAD_FRAME, '"blendshapes" must be an object of ARKit name -> value')
    for name, value in shapes.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise IngestError(BAD_FRAME, f'value of {name!r} is not a number: {value!r}')
    try:
        vector = arkit.from_mapping(shapes)
    except KeyError as exc:
        message = exc.args[0]
        reason = MISSING_NAME if message.startswith('missing') else UNKNOWN_NAME
        raise IngestError(reason, message) from None
    return Frame(float(t), _check_values(vector, arkit.ARKIT_NAMES))


def decode_livelink_datagram(data: bytes) -> Frame | None:
    """Decode one Live Link Face datagram; None for the app's face-less packets."""
    try:
        packet = parse_livelink_packet(data)
    except LiveLinkFormatError as exc:
        message = str(exc)
        if message.startswith('oversized'):
            reason = OVERSIZED
        elif message.startswith(('truncated', 'empty')):
            reason = TRUNCATED
        else:
            reason = BAD_PACKET
        raise IngestError(reason, message) from None
    if packet.values is None:  # the app's packets without a face
        return None
    raw = np.asarray(packet.values[: arkit.NUM_BLENDSHAPES], dtype=np.float64)
    return Frame(packet.time, _check_values(raw, arkit.ARKIT_NAMES))


def encode_answer(t: float | None, commands: Iterable[float] | None, error: str | None = None,
                  note: str | None = None) -> bytes:
    """One answer line: ``{"ack": t, "commands": [ints] | null}`` plus "error" or "note"."""
    answer: dict[str, Any] = {
        'ack': t,
        'commands': None if commands is None else [round(float(c)) for c in commands],
    }
    if error is not None:
        answer['error'] = error
    if note is not None:
        answer['note'] = note
    return (json.dumps(answer) + '\n').encode()


def decode_answers(buffer: bytes) -> tuple[list[dict[str, Any]], bytes]:
    """The complete answer lines at the start of a client's receive buffer, decoded (the
    inverse of encode_answer), and the incomplete rest to keep for the next read."""
    *lines, rest = buffer.split(b'\n')
    return [json.loads(line) for line in lines], rest


def encode_json_frame(t: float, blendshapes: np.ndarray, token: str | None = None) -> bytes:
    """The frame a ``tcp_json`` sender writes (the inverse of decode_json_frame); the first
    frame of a connection to a node with a token carries it (`live.tokens`)."""
    frame: dict[str, Any] = {'t': float(t), 'blendshapes': arkit.to_mapping(blendshapes)}
    if token is not None:
        frame['token'] = token
    return (json.dumps(frame) + '\n').encode()


class LineSplitter:
    """Splits a TCP byte stream into lines, refusing lines longer than `max_bytes`.

    An oversized line is reported once as an IngestError and skipped up to its newline, so a
    client that sends garbage cannot make the server buffer without bound.
    """

    def __init__(self, max_bytes: int = MAX_FRAME_BYTES) -> None:
        self.max_bytes = max_bytes
        self._buffer = bytearray()
        self._skipping = False

    @property
    def in_line(self) -> bool:
        """Whether part of a line has come and its newline not yet (skipped bytes count)."""
        return bool(self._buffer) or self._skipping

    def feed(self, data: bytes) -> list[bytes | IngestError]:
        """The complete lines in `data` so far, and an IngestError per oversized one."""
        out: list[bytes | IngestError] = []
        self._buffer += data
        while True:
            newline = self._buffer.find(b'\n')
            if newline < 0:
                if len(self._buffer) > self.max_bytes:
                    if not self._skipping:
                        out.append(IngestError(
                            OVERSIZED, f'line longer than the limit of {self.max_bytes} bytes'))
                    self._skipping = True
                    self._buffer.clear()
                return out
            line = bytes(self._buffer[:newline]).rstrip(b'\r')
            del self._buffer[:newline + 1]
            if self._skipping:
                self._skipping = False  # the tail of an oversized line: already reported
                continue
            if len(line) > self.max_bytes:
                out.append(IngestError(
                    OVERSIZED, f'frame of {len(line)} bytes exceeds the limit of {self.max_bytes}'))
            elif line.strip():
                out.append(line)


class ClientFilter:
    """`allowed_clients`: IP addresses or networks (CIDR); an empty list allows everyone."""

    def __init__(self, allowed: Iterable[str] = ()) -> None:
        self.networks = []
        for entry in allowed:
            entry = entry.strip()
            if not entry:
                continue
            try:
                self.networks.append(ipaddress.ip_network(entry, strict=False))
            except ValueError:
                raise ValueError(f'allowed_clients: {entry!r} is not an IP address or network') from None

    def allows(self, address: str) -> bool:
        """Whether `address` may send (always, without a list)."""
        if not self.networks:
            return True
        try:
            ip = ipaddress.ip_address(address)
        except ValueError:
            return False
        return any(ip in net for net in self.networks)

    def check(self, address: str) -> None:
        """IngestError (not_allowed) unless `address` may send."""
        if not self.allows(address):
            raise IngestError(NOT_ALLOWED, f'client {address} is not in allowed_clients')


class WarningThrottle:
    """At most one warning per reason every `period` seconds, counting the ones held back."""

    def __init__(self, period: float = 2.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = period
        self.clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def message(self, reason: str, text: str) -> str | None:
        """The text to log now (with a count of suppressed ones), or None to stay quiet."""
        now = self.clock()
        last = self._last.get(reason)
        if last is not None and now - last < self.period:
            self._held[reason] = self._held.get(reason, 0) + 1
            return None
        self._last[reason] = now
        held = self._held.pop(reason, 0)
        return text + (f' ({held} more like this suppressed)' if held else '')
