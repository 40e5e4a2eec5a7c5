"""rosbag2 bags through the `rosbags` library: MCAP storage, format version 9.

Long recordings (a collection runs for hours) are written as a *split bag*: a folder holding
`metadata.yaml` and several `<name>_<k>.mcap` files, each one closed and complete, the layout
`ros2 bag record --max-bag-size` makes and `ros2 bag info` reads. A checkpoint writes one
finished file and then atomically replaces `metadata.yaml`; a crash at any moment leaves the
bag as of the last checkpoint, and an orphan file (written, not yet listed) is removed on
resume. Nothing that was checkpointed is lost and nothing is written twice.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.stores.ros2_jazzy import (
    std_msgs__msg__Float32MultiArray as Float32MultiArray,
)
from rosbags.typesys.stores.ros2_jazzy import (
    std_msgs__msg__MultiArrayDimension as MultiArrayDimension,
)
from rosbags.typesys.stores.ros2_jazzy import (
    std_msgs__msg__MultiArrayLayout as MultiArrayLayout,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)   # its classes are the typed ones imported above
FLOAT32_MULTIARRAY = 'std_msgs/msg/Float32MultiArray'

METADATA = 'metadata.yaml'


class BagError(RuntimeError):
    """A bag that is missing, malformed or does not hold what was expected."""


class BagSpaceError(BagError):
    """A checkpoint that could not be written (the disk full, a file size limit, I/O): the bag
    is as of its last checkpoint; the message names the bag and the space left."""


def _space_error(path: Path, exc: OSError, messages: int) -> BagSpaceError:
    """The clear error for a checkpoint that failed with `exc`."""
    try:
        usage = shutil.disk_usage(path)
        space = f'{usage.free / 2**20:.1f} MiB free of {usage.total / 2**20:.0f} MiB on its file system'
    except OSError:
        space = 'free space unknown'
    name = errno.errorcode.get(exc.errno or 0, 'OSError')
    why = {errno.ENOSPC: 'the disk is full', errno.EDQUOT: 'the disk quota is used up',
           errno.EFBIG: 'a file would exceed the size limit (ulimit -f)'}.get(exc.errno or 0,
                                                                               'it could not write')
    return BagSpaceError(f'{path}: checkpoint of {messages} messages not written: {why} '
                         f'({name}: {exc.strerror or exc}); {space}; the bag keeps what its last '
                         'checkpoint listed')


def encode_multiarray(values: ArrayLike, label: str) -> bytes:
    """A 1-D float vector as a serialised std_msgs/Float32MultiArray with one labelled dim."""
    data = np.asarray(values, dtype=np.float32).reshape(-1)
    dim = MultiArrayDimension(label=label, size=data.size, stride=data.size)
    msg = Float32MultiArray(layout=MultiArrayLayout(dim=[dim], data_offset=0), data=data)
    return bytes(TYPESTORE.serialize_cdr(msg, FLOAT32_MULTIARRAY))


def decode_multiarray(raw: bytes | memoryview) -> NDArray[np.float32]:
    """The float32 data of a serialised std_msgs/Float32MultiArray."""
    # deserialize_cdr is typed as returning object; for this type name it is this class
    msg = cast(Float32MultiArray, TYPESTORE.deserialize_cdr(raw, FLOAT32_MULTIARRAY))
    return np.asarray(msg.data, dtype=np.float32)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w') as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def read_metadata(path: Path) -> dict[str, Any]:
    """The `rosbag2_bagfile_information` of a bag's metadata.yaml; BagError if it has none."""
    meta_path = Path(path) / METADATA
    try:
        data = yaml.safe_load(meta_path.read_text())
        info: dict[str, Any] = data['rosbag2_bagfile_information']
        return info
    except OSError as exc:
        raise BagError(f'{path}: not a bag: cannot read {METADATA}: {exc.strerror or exc}') from None
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'{path}: malformed {METADATA}: {exc}') from None


def _merge_metadata(base: dict[str, Any] | None, segment: dict[str, Any]) -> dict[str, Any]:
    """Metadata of a split bag after adding one finished segment file."""
    if base is None:
        return segment
    merged = dict(base)
    merged['relative_file_paths'] = base['relative_file_paths'] + segment['relative_file_paths']
    merged['files'] = base['files'] + segment['files']
    merged['message_count'] = base['message_count'] + segment['message_count']
    start = min(
        base['starting_time']['nanoseconds_since_epoch'],
        segment['starting_time']['nanoseconds_since_epoch'],
    )
    end = max(
        f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
        for f in merged['files']
    )
    merged['starting_time'] = {'nanoseconds_since_epoch': start}
    merged['duration'] = {'nanoseconds': end - start}
    topics = {t['topic_metadata']['name']: dict(t) for t in base['topics_with_message_count']}
    for t in segment['topics_with_message_count']:
        name = t['topic_metadata']['name']
        if name in topics:
            topics[name]['message_count'] += t['message_count']
        else:
            topics[name] = dict(t)
    merged['topics_with_message_count'] = list(topics.values())
    merged['custom_data'] = segment.get('custom_data') or base.get('custom_data')
    return merged


@dataclass(frozen=True)
class Topic:
    """A topic to write: its name and message type."""

    name: str
    msgtype: str = FLOAT32_MULTIARRAY


class SplitBagWriter:
    """Crash-safe, resumable bag writer: buffer messages, `checkpoint()` makes them durable.

    Opening an existing bag (``resume=True``) keeps everything its metadata lists and removes
    files a crash left unlisted, except the files named in `keep` (a writer's own resume state,
    which it replaces atomically itself). Without ``resume`` the path must not exist.
    """

    def __init__(
        self,
        path: str | Path,
        topics: Iterable[Topic],
        *,
        resume: bool = False,
        custom_data: dict[str, str] | None = None,
        keep: Iterable[str] = (),
    ) -> None:
        self.path = Path(path)
        self.keep = frozenset(keep)
        self.topics = {t.name: t for t in topics}
        self.custom_data = dict(custom_data or {})
        self._pending: list[tuple[str, int, bytes]] = []
        self.metadata: dict[str, Any] | None = None
        if self.path.exists() and not resume:
            raise BagError(f'{self.path}: already exists (use resume to continue it)')
        self.path.mkdir(parents=True, exist_ok=True)
        if (self.path / METADATA).exists():
            self.metadata = read_metadata(self.path)
        self._remove_orphans()

    @property
    def existing_custom_data(self) -> dict[str, str]:
        """The custom_data the bag's metadata held when it was opened."""
        return dict((self.metadata or {}).get('custom_data') or {})

    def _listed(self) -> set[str]:
        return set((self.metadata or {}).get('relative_file_paths', []))

    def _remove_orphans(self) -> None:
        listed = self._listed()
        for child in self.path.iterdir():
            if child.name == METADATA or child.name in listed or child.name in self.keep:
                continue
            if child.is_dir():
                shutil.rmtree(child)
            else:
                child.unlink()

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Buffer one serialised message; durable at the next `checkpoint()`."""
        if topic not in self.topics:
            raise BagError(f'{self.path}: topic {topic!r} was not declared')
        self._pending.append((topic, int(timestamp_ns), data))

    @property
    def pending(self) -> int:
        """Number of messages buffered since the last checkpoint."""
        return len(self._pending)

    def checkpoint(self, custom_data: dict[str, str] | None = None) -> None:
        """Write the buffered messages as one finished file and list it in metadata.yaml."""
        if custom_data:
            self.custom_data.update(custom_data)
        try:
            if self._pending or self.metadata is None:
                self._write_segment()
            elif custom_data:  # metadata-only update: no empty storage file
                meta = dict(self.metadata, custom_data=dict(self.custom_data))
                _atomic_write(self.path / METADATA,
                              yaml.safe_dump({'rosbag2_bagfile_information': meta}))
                self.metadata = meta
        except OSError as exc:
            # What was written of this checkpoint is not listed (resume would remove it):
            # removing it now gives the space back at once.
            with contextlib.suppress(OSError):
                self._remove_orphans()
            raise _space_error(self.path, exc, len(self._pending)) from None
        self._pending.clear()

    def _write_segment(self) -> None:
        """The buffered messages as one finished file, then metadata.yaml listing it."""
        index = len(self._listed())
        stem = f'{self.path.name}_{index}'
        staging = self.path / '.staging'
        if staging.exists():
            shutil.rmtree(staging)
        staging.mkdir()
        seg_dir = staging / stem
        writer = Writer(seg_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, str(value))
        writer.open()
        conns = {
            name: writer.add_connection(name, t.msgtype, typestore=TYPESTORE)
            for name, t in self.topics.items()
        }
        for topic, stamp, data in self._pending:
            writer.write(conns[topic], stamp, data)
        writer.close()
        segment = read_metadata(seg_dir)
        # rosbags lists topics with zero messages too; keep the split bag's list tidy.
        segment['topics_with_message_count'] = [
            t for t in segment['topics_with_message_count'] if t['message_count'] > 0
        ] or segment['topics_with_message_count']
        seg_file = seg_dir / segment['relative_file_paths'][0]
        with open(seg_file, 'rb') as fh:
            os.fsync(fh.fileno())
        final = self.path / seg_file.name
        os.replace(seg_file, final)
        _fsync_dir(self.path)
        merged = _merge_metadata(self.metadata, segment)
        merged['custom_data'] = dict(self.custom_data) or None
        _atomic_write(self.path / METADATA, yaml.safe_dump({'rosbag2_bagfile_information': merged}))
        self.metadata = merged
        shutil.rmtree(staging)

    def close(self) -> None:
        """Checkpoint what is still buffered."""
        self.checkpoint()


def write_bag(
    path: str | Path,
    messages: Iterable[tuple[str, int, bytes]],
    *,
    custom_data: dict[str, str] | None = None,
    topics: Iterable[Topic] | None = None,
) -> None:
    """Write a whole (small) bag in one go; leaves nothing behind if it fails."""
    messages = list(messages)
    topic_list = list(topics) if topics else [Topic(n) for n in dict.fromkeys(m[0] for m in messages)]
    path = Path(path)
    try:
        writer = SplitBagWriter(path, topic_list, custom_data=custom_data)
        for topic, stamp, data in messages:
            writer.write(topic, stamp, data)
        writer.close()
    except BaseException:
        if path.exists() and not (path / METADATA).exists():
            shutil.rmtree(path, ignore_errors=True)
        raise


def iter_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, timestamp ns, raw CDR) in timestamp order; BagError names what is wrong."""
    path = Path(path)
    if not (path / METADATA).is_file():
        raise BagError(f'{path}: not a rosbag2 bag (no {METADATA})')
    try:
        with Reader(path) as reader:
            wanted = [c for c in reader.connections if topics is None or c.topic in set(topics)]
            for conn, stamp, raw in reader.messages(connections=wanted):
                yield conn.topic, stamp, raw
    except ReaderError as exc:
        raise BagError(f'{path}: {exc}') from None


def bag_topics(path: str | Path) -> dict[str, int]:
    """Topic name -> message count, from the metadata."""
    meta = read_metadata(Path(path))
    return {
        t['topic_metadata']['name']: int(t['message_count'])
        for t in meta.get('topics_with_message_count', [])
    }


def bag_custom_data(path: str | Path) -> dict[str, str]:
    """The bag's custom_data (string keys and values), {} if it has none."""
    return dict(read_metadata(Path(path)).get('custom_data') or {})


def read_multiarray_topic(
    path: str | Path, topic: str
) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """All Float32MultiArray messages of one topic: (timestamps (N,), values (N, D))."""
    stamps, rows = [], []
    for _, stamp, raw in iter_messages(path, [topic]):
        stamps.append(stamp)
        rows.append(decode_multiarray(raw))
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 0), dtype=np.float32)
    sizes = {r.size for r in rows}
    if len(sizes) != 1:
        raise BagError(f'{path}: topic {topic!r} has messages of different sizes {sorted(sizes)}')
    return np.array(stamps, dtype=np.int64), np.stack(rows)
