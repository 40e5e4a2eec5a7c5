"""Live Link Face formats: the CSV export and the UDP packet (see shared notes/formats.md).

Both are parsed by name or by length prefix, never by fixed offsets: the CSV's column order is
not the canonical one, and the UDP packet's device id is not always 36 bytes.
"""

from __future__ import annotations

import csv
import gzip
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from face_retarget.face import arkit

LIVELINK_FPS = 60.0
LIVELINK_VALUE_COUNT = arkit.NUM_BLENDSHAPES + len(arkit.LIVELINK_ROTATIONS)  # 61
MAX_PACKET_BYTES = 4096


class LiveLinkFormatError(ValueError):
    """A CSV or packet that does not follow the Live Link Face format; says where and why."""


# ---- CSV ---------------------------------------------------------------------------------
def parse_timecode(text: str, fps: float = LIVELINK_FPS) -> float:
    """`HH:MM:SS:FF.fff` -> seconds (the frame field may carry a fraction)."""
    parts = text.strip().split(':')
    if len(parts) != 4:
        raise ValueError(f'timecode {text!r} is not HH:MM:SS:FF.fff')
    hours, minutes, seconds = (int(p) for p in parts[:3])
    frames = float(parts[3])
    return hours * 3600 + minutes * 60 + seconds + frames / fps


@dataclass(frozen=True)
class Recording:
    """Frames of a take: times in seconds from the first frame, (N, 52) canonical values."""

    times: NDArray[np.float64]
    blendshapes: NDArray[np.float64]
    source: str = ''


def read_livelink_csv(path: str | Path, fps: float = LIVELINK_FPS) -> Recording:
    """Read a Live Link Face CSV export. Columns by name; repeated rows are dropped."""
    path = Path(path)
    try:
        fh = open(path, newline='')  # noqa: SIM115 - `with fh` below: only open()'s error is 'cannot read'
    except OSError as exc:
        raise LiveLinkFormatError(f'{path}: cannot read: {exc.strerror or exc}') from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise LiveLinkFormatError(f'{path}: empty file, no header row') from None
        except (csv.Error, UnicodeDecodeError) as exc:
            raise LiveLinkFormatError(f'{path}: not a CSV file: {exc}') from None
        header = [h.strip() for h in header]
        lowered = [h.lower() for h in header]
        if 'timecode' not in lowered:
            raise LiveLinkFormatError(f'{path}: missing column Timecode')
        t_col = lowered.index('timecode')
        try:
            columns = arkit.column_indices(header)
        except KeyError as exc:
            raise LiveLinkFormatError(f'{path}: {exc.args[0]}') from None
        times: list[float] = []
        rows: list[NDArray[np.float64]] = []
        seen_stamps: set[str] = set()
        try:
            for line_no, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) < len(header):
                    raise LiveLinkFormatError(
                        f'{path}: line {line_no}: {len(row)} cells, header has {len(header)}'
                    )
                stamp = row[t_col].strip()
                if stamp in seen_stamps:
                    continue  # the app repeats rows; keep the first
                try:
                    t = parse_timecode(stamp, fps)
                except ValueError as exc:
                    raise LiveLinkFormatError(f'{path}: line {line_no}: {exc}') from None
                values = np.empty(arkit.NUM_BLENDSHAPES)
                for col, idx in columns.items():
                    cell = row[col]
                    try:
                        value = float(cell)
                    except ValueError:
                        raise LiveLinkFormatError(
                            f'{path}: line {line_no}, column {header[col]}: '
                            f'not a number: {cell!r}'
                        ) from None
                    if not math.isfinite(value):
                        raise LiveLinkFormatError(
                            f'{path}: line {line_no}, column {header[col]}: not finite: {cell!r}'
                        )
                    values[idx] = value
                seen_stamps.add(stamp)
                times.append(t)
                rows.append(values)
        except (csv.Error, UnicodeDecodeError) as exc:
            raise LiveLinkFormatError(f'{path}: malformed CSV: {exc}') from None
    if not rows:
        raise LiveLinkFormatError(f'{path}: no frames')
    stamps = np.array(times)
    return Recording(times=stamps - stamps[0], blendshapes=np.clip(np.stack(rows), 0.0, 1.0),
                     source=str(path))


# ---- UDP ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class LiveLinkPacket:
    """One Live Link Face UDP packet: header fields and, when it carries a face, the raw values."""

    version: int
    device_id: str
    subject: str
    frame: int = 0
    sub_frame: float = 0.0
    fps_numerator: int = 60
    fps_denominator: int = 1
    values: NDArray[np.float64] | None = None  # (61,) raw floats, or None for a packet without a face

    @property
    def has_face(self) -> bool:
        """Whether the packet carries a face (a packet without one is not an error)."""
        return self.values is not None

    @property
    def blendshapes(self) -> NDArray[np.float64]:
        """The 52 shapes, clamped to [0, 1] (the app sends up to ~1.05)."""
        if self.values is None:
            raise LiveLinkFormatError('packet carries no face')
        return np.clip(self.values[: arkit.NUM_BLENDSHAPES], 0.0, 1.0)

    @property
    def time(self) -> float:
        """The frame's time in seconds (frame and sub-frame at the packet's frame rate; 0 without one)."""
        rate = self.fps_numerator / self.fps_denominator if self.fps_denominator else 0.0
        return (self.frame + self.sub_frame) / rate if rate else 0.0


def _read_string(data: bytes, pos: int, what: str) -> tuple[str, int]:
    if pos + 4 > len(data):
        raise LiveLinkFormatError(f'truncated packet: no length for {what} at byte {pos}')
    (length,) = struct.unpack_from('>i', data, pos)
    pos += 4
    if length < 0 or pos + length > len(data):
        raise LiveLinkFormatError(
            f'truncated packet: {what} claims {length} bytes, {len(data) - pos} left'
        )
    try:
        text = data[pos:pos + length].decode('utf-8')
    except UnicodeDecodeError:
        raise LiveLinkFormatError(f'{what} is not UTF-8') from None
    return text, pos + length


def parse_livelink_packet(data: bytes) -> LiveLinkPacket:
    """Decode one Live Link Face UDP packet; raises LiveLinkFormatError saying why not."""
    if len(data) > MAX_PACKET_BYTES:
        raise LiveLinkFormatError(f'oversized packet: {len(data)} bytes')
    if len(data) < 1:
        raise LiveLinkFormatError('empty packet')
    version = data[0]
    device_id, pos = _read_string(data, 1, 'device id')
    subject, pos = _read_string(data, pos, 'subject name')
    if pos == len(data):
        return LiveLinkPacket(version, device_id, subject)  # no face: not an error
    header = struct.Struct('>ifiiB')
    if pos + header.size > len(data):
        raise LiveLinkFormatError(f'truncated packet: frame header needs {header.size} bytes')
    frame, sub_frame, num, den, count = header.unpack_from(data, pos)
    pos += header.size
    if count < arkit.NUM_BLENDSHAPES:
        raise LiveLinkFormatError(f'packet has {count} values, needs at least 52')
    if pos + 4 * count != len(data):
        raise LiveLinkFormatError(
            f'truncated packet: {count} values need {4 * count} bytes, {len(data) - pos} left'
        )
    values = np.frombuffer(data, dtype='>f4', count=count, offset=pos).astype(np.float64)
    if not np.isfinite(values[: arkit.NUM_BLENDSHAPES]).all():
        raise LiveLinkFormatError('packet has NaN or inf blendshape values')
    return LiveLinkPacket(version, device_id, subject, frame, sub_frame, num, den, values)


def encode_livelink_packet(
    blendshapes: ArrayLike,
    *,
    frame: int,
    device_id: str = 'FACE-RETARGET-STREAM',
    subject: str = 'face_retarget',
    fps: int = 60,
    sub_frame: float = 0.0,
    rotations: ArrayLike | None = None,
    version: int = 6,
) -> bytes:
    """Build a packet the way the app does (61 values: 52 shapes then 9 rotations)."""
    shapes = np.asarray(blendshapes, dtype=np.float64).reshape(-1)
    if shapes.size != arkit.NUM_BLENDSHAPES:
        raise ValueError(f'expected 52 blendshapes, got {shapes.size}')
    rot = np.zeros(len(arkit.LIVELINK_ROTATIONS)) if rotations is None else rotations
    dev, subj = device_id.encode(), subject.encode()
    values = np.concatenate([shapes, rot]).astype('>f4')
    return b''.join([
        struct.pack('>B', version),
        struct.pack('>i', len(dev)), dev,
        struct.pack('>i', len(subj)), subj,
        struct.pack('>ifiiB', frame, sub_frame, fps, 1, values.size),
        values.tobytes(),
    ])


def read_gesichter(path: str | Path) -> list[bytes]:
    """Packets of a `.gesichter` capture: gzip of u8 version, u32 count, (u32 len, packet)*."""
    path = Path(path)
    try:
        blob = gzip.decompress(path.read_bytes())
    except (OSError, EOFError) as exc:
        raise LiveLinkFormatError(f'{path}: not a gzip capture: {exc}') from None
    if len(blob) < 5:
        raise LiveLinkFormatError(f'{path}: too short for a capture header')
    (count,) = struct.unpack_from('>I', blob, 1)
    pos, packets = 5, []
    for k in range(count):
        if pos + 4 > len(blob):
            raise LiveLinkFormatError(f'{path}: truncated at packet {k}')
        (length,) = struct.unpack_from('>I', blob, pos)
        pos += 4
        if pos + length > len(blob):
            raise LiveLinkFormatError(f'{path}: packet {k} claims {length} bytes past the end')
        packets.append(blob[pos:pos + length])
        pos += length
    return packets


def recording_from_capture(path: str | Path) -> Recording:
    """A `.gesichter` capture's packets with a face as a take: times from its first frame."""
    packets = [parse_livelink_packet(p) for p in read_gesichter(path)]
    faces = [p for p in packets if p.has_face]
    if not faces:
        raise LiveLinkFormatError(f'{path}: no packet carries a face')
    times = np.array([p.time for p in faces])
    return Recording(times=times - times[0], blendshapes=np.stack([p.blendshapes for p in faces]),
                     source=str(path))


GZIP_MAGIC = b'\x1f\x8b'


def read_take(path: str | Path) -> Recording:
    """A recorded take, whichever way Live Link Face recorded it: a `.gesichter` capture of
    its UDP packets (gzip, told by its first bytes) or a CSV export."""
    path = Path(path)
    try:
        with open(path, 'rb') as fh:
            head = fh.read(2)
    except OSError as exc:
        raise LiveLinkFormatError(f'{path}: cannot read: {exc.strerror or exc}') from None
    return recording_from_capture(path) if head == GZIP_MAGIC else read_livelink_csv(path)
