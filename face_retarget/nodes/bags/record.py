"""`bag_record`: record topics to a rosbag2 bag (MCAP) with rosbags; there is no `ros2 bag` here.

Topics are named in the parameter `topics` (relative names resolve in the node's namespace and
are stored as given, so a bag recorded under /face replays under any namespace). Each topic's
type and QoS are discovered from its publishers, the way `ros2 bag record` does: reliable or
best effort and transient local as the publishers offer. Messages are stored as the serialized
bytes that arrived (never re-encoded). The bag is a crash-safe split bag (`data.bagio`): every
`checkpoint_period` seconds what arrived becomes durable (that parameter may be changed at run
time; `topics` and `out` are read-only).
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from face_retarget.data.bagio import TYPESTORE, BagError, SplitBagWriter, Topic
from face_retarget.nodes.common import StartupError, declare, run_node


def import_message_type(type_name: str) -> Any:
    """'std_msgs/msg/Float32MultiArray' -> the rclpy message class."""
    package, _, name = type_name.rpartition('/')
    return getattr(importlib.import_module(package.replace('/', '.')), name)


class BagRecordNode(Node):
    """Records the named topics, as the serialized bytes that arrive, into a split bag."""

    def __init__(self) -> None:
        super().__init__('bag_record')
        topics = declare(self, 'topics', [''], 'topics to record (relative or absolute names)')
        out = declare(self, 'out', '', 'output bag folder (must not exist)')
        period = declare(self, 'checkpoint_period', 2.0, 'seconds between durable checkpoints',
                         lo=0.1, hi=3600.0, on_set=self._set_checkpoint_period)
        self.topics = [t for t in topics if t]
        if not self.topics:
            raise StartupError('parameter topics is empty: name at least one topic to record')
        if not out:
            raise StartupError('parameter out (the bag folder) is required')
        try:
            self.writer = SplitBagWriter(out, [], custom_data={'recorded_by': 'face_retarget bag_record'})
        except BagError as exc:
            raise StartupError(str(exc)) from None
        self.out = Path(out)
        self._recording: dict[str, object] = {}
        self.counts = dict.fromkeys(self.topics, 0)
        self._last_stamp = 0
        self.create_timer(0.2, self._discover)
        self._checkpoints = self.create_timer(period, self._checkpoint)
        self.get_logger().info(f'recording {self.topics} to {self.out}')

    def _set_checkpoint_period(self, period: float) -> None:
        self._checkpoints.timer_period_ns = round(period * 1e9)
        self._checkpoints.reset()

    def _discover(self) -> None:
        for name in self.topics:
            if name in self._recording:
                continue
            full = self.resolve_topic_name(name)
            infos = self.get_publishers_info_by_topic(full)
            if not infos:
                continue
            type_name = infos[0].topic_type
            if type_name not in TYPESTORE.types:
                self.get_logger().error(f'{full}: type {type_name} unknown to rosbags; not recorded')
                self._recording[name] = None
                continue
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            qos = QoSProfile(
                depth=100,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            )
            self.writer.topics[name] = Topic(name, type_name)
            self._recording[name] = self.create_subscription(
                import_message_type(type_name), full, self._recorder(name), qos, raw=True)
            self.get_logger().info(f'recording {full} ({type_name})')

    def _recorder(self, name: str) -> Callable[[bytes], None]:
        return lambda raw: self._on_message(name, raw)

    def _on_message(self, name: str, raw: bytes) -> None:
        # Unique increasing receive stamps, like ros2 bag's receive-time stamps.
        self._last_stamp = max(time.time_ns(), self._last_stamp + 1)
        self.writer.write(name, self._last_stamp, bytes(raw))
        self.counts[name] += 1

    def _checkpoint(self) -> None:
        if self.writer.pending:
            self.writer.checkpoint()

    def destroy_node(self) -> None:
        """Checkpoint what arrived, then stop."""
        self._checkpoint()
        if self.writer.metadata is None:
            self.get_logger().warning(f'nothing arrived on {self.topics}; {self.out} holds no bag')
        else:
            self.get_logger().info(f'{self.out}: {self.counts}')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """The `bag_record` executable: run the node until SIGINT."""
    return run_node(BagRecordNode, 'bag_record', args)


if __name__ == '__main__':
    sys.exit(main())
