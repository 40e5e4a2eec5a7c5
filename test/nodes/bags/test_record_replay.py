"""`bag_record` and `bag_replay` (nodes/bags): a committed human bag replayed and recorded."""

from __future__ import annotations

import numpy as np
import pytest
from support import BAGS, NodeProcess, assert_clean_exit, node_processes, wait_until

from face_retarget.data.bagio import BagError, bag_topics, read_multiarray_topic
from face_retarget.data.collection import COMMANDS_TOPIC, RAW_TOPIC

pytestmark = [pytest.mark.process, pytest.mark.graph]

HUMAN_BAG = BAGS / 'human_alex_rom_3_12s'


def _recorded(bag, topic: str) -> int:
    """Messages of `topic` in the bag's last checkpoint (0 before the first)."""
    try:
        return bag_topics(bag).get(topic, 0)
    except BagError:
        return 0


def test_bag_replay_and_record_round_trip(ros_domain, tmp_path):
    out = tmp_path / 'recorded'
    with node_processes(ros_domain, [
        ('bag_record', {'topics': [RAW_TOPIC, COMMANDS_TOPIC], 'out': str(out),
                        'checkpoint_period': 0.5}),
    ], tmp_path) as procs:
        procs['bag_record'].wait_for_output('recording [')
        replay = NodeProcess('bag_replay', ros_domain,
                             {'bag': str(HUMAN_BAG), 'rate': 6.0, 'topics': [RAW_TOPIC],
                              'wait_for_subscribers': 20.0}, log_dir=tmp_path)
        code, replay_out = replay.wait(60)
        assert_clean_exit('bag_replay', code, replay_out)
        assert 'replayed 361 messages' in replay_out
        # Stopping the recorder now could cut off messages still in flight: wait until all
        # of them are in one of its checkpoints.
        assert wait_until(lambda: _recorded(out, RAW_TOPIC) >= 361, 30), _recorded(out, RAW_TOPIC)
    stamps_in, frames_in = read_multiarray_topic(HUMAN_BAG, RAW_TOPIC)
    stamps_out, frames_out = read_multiarray_topic(out, RAW_TOPIC)
    # Reliable on both ends: every message, in order, byte for byte the same values.
    np.testing.assert_array_equal(frames_out, frames_in)
    # Recorded at 6x speed: the recording spans about 1/6 of the original.
    span_in = (stamps_in[-1] - stamps_in[0]) / 1e9
    span_out = (stamps_out[-1] - stamps_out[0]) / 1e9
    assert span_in / 6 * 0.7 < span_out < span_in / 6 * 2.0, (span_in, span_out)
