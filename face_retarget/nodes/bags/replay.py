"""`bag_replay`: publish a bag's topics at the recorded rate, or scaled by `rate`.

Messages are published as the serialized bytes stored in the bag (any type rclpy and rosbags
both know), on the bag's topic names resolved in this node's namespace. Publishers are
reliable (which also reaches best-effort subscribers). Replay starts once every topic has a
subscriber or after `wait_for_subscribers` seconds; with `loop` it starts over; otherwise the
node exits when the bag is done (`exit_when_done`). `rate` (from the current position on),
`loop`, `wait_for_subscribers` and `exit_when_done` take effect when set at run time; `bag` and
`topics` are read-only.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from face_retarget.data.bagio import BagError, iter_messages, read_metadata
from face_retarget.nodes.bags.record import import_message_type
from face_retarget.nodes.common import StartupError, declare, run_node, setter


class BagReplayNode(Node):
    """Publishes a bag's topics on its recorded timing (scaled by `rate`)."""

    def __init__(self) -> None:
        super().__init__('bag_replay')
        bag = declare(self, 'bag', '', 'bag folder to replay')
        self.rate = declare(self, 'rate', 1.0, 'playback speed (2: twice as fast)', lo=0.01, hi=1000.0,
                            on_set=self._set_rate)
        topics = declare(self, 'topics', [''], 'topics to replay (empty: all)')
        self.loop = declare(self, 'loop', False, 'start over at the end', on_set=setter(self, 'loop'))
        self.wait = declare(self, 'wait_for_subscribers', 5.0,
                            'seconds to wait for subscribers before starting', lo=0.0, hi=600.0,
                            on_set=setter(self, 'wait'))
        self.exit_when_done = declare(self, 'exit_when_done', True, 'shut down at the end of the bag',
                                      on_set=setter(self, 'exit_when_done'))
        if not bag:
            raise StartupError('parameter bag is required')
        self.bag = Path(bag)
        try:
            meta = read_metadata(self.bag)
        except BagError as exc:
            raise StartupError(str(exc)) from None
        wanted = {t for t in topics if t}
        available = {t['topic_metadata']['name']: t['topic_metadata']['type']
                     for t in meta.get('topics_with_message_count', [])}
        missing = wanted - set(available)
        if missing:
            raise StartupError(f'{self.bag}: no topics {sorted(missing)}; it has {sorted(available)}')
        self.selected = {n: t for n, t in available.items() if not wanted or n in wanted}
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.publishers_ = {
            name: self.create_publisher(import_message_type(type_name), name, qos)
            for name, type_name in self.selected.items()
        }
        self.published = 0
        self._created = time.monotonic()
        self._messages: Iterator[tuple[str, int, bytes]] | None = None
        self._next: tuple[str, int, bytes] | None = None
        self._first_stamp: int | None = None  # bag time (ns) replayed at monotonic time _t0
        self._t0 = 0.0
        self._timer = self.create_timer(0.002, self._tick)

    def _set_rate(self, rate: float) -> None:
        """A new speed from the current position on: the bag time reached so far is kept."""
        if self._messages is not None and self._first_stamp is not None:
            now = time.monotonic()
            self._first_stamp += round((now - self._t0) * self.rate * 1e9)
            self._t0 = now
        self.rate = rate

    def _start(self) -> Iterator[tuple[str, int, bytes]]:
        self._messages = messages = iter_messages(self.bag, list(self.selected))
        self._first_stamp = None
        self._t0 = time.monotonic()
        self._next = next(messages, None)
        return messages

    def _tick(self) -> None:
        messages = self._messages
        if messages is None:
            ready = all(p.get_subscription_count() > 0 for p in self.publishers_.values())
            if not ready and time.monotonic() - self._created < self.wait:
                return
            messages = self._start()
        now = time.monotonic()
        while self._next is not None:
            topic, stamp, raw = self._next
            if self._first_stamp is None:
                self._first_stamp = stamp
            due = self._t0 + (stamp - self._first_stamp) / 1e9 / self.rate
            if due > now:
                return
            self.publishers_[topic].publish(bytes(raw))
            self.published += 1
            self._next = next(messages, None)
        if self.loop:
            self._start()
            return
        self._timer.cancel()
        self.get_logger().info(f'{self.bag}: replayed {self.published} messages')
        if self.exit_when_done:
            rclpy.try_shutdown(context=self.context)


def main(args: list[str] | None = None) -> int:
    """The `bag_replay` executable: run the node until SIGINT."""
    return run_node(BagReplayNode, 'bag_replay', args)


if __name__ == '__main__':
    sys.exit(main())
