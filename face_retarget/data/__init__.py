"""Data: rosbag2 bags, the paper's automatic collection, datasets, and Live Link Face formats.

- `bagio`: rosbag2 bags (MCAP, format 9) through `rosbags`, crash-safe split bags;
- `collection`: commands (random, or a `CommandSampler`'s) -> the face -> a resumable
  collection bag (paper, III-A);
- `dataset`: collection bags -> arrays, calibrated targets, the seeded 8:1:1 split;
- `livelink`: Live Link Face's CSV takes, UDP packets and `.gesichter` captures.

No torch, no ROS.
"""

from face_retarget.data.bagio import (
    BagError,
    BagSpaceError,
    SplitBagWriter,
    Topic,
    bag_custom_data,
    bag_topics,
    decode_multiarray,
    encode_multiarray,
    iter_messages,
    read_metadata,
    read_multiarray_topic,
    write_bag,
)
from face_retarget.data.collection import (
    COLLECT_SETTLE_MODES,
    COMMANDS_TOPIC,
    OBSERVED_TOPIC,
    RAW_TOPIC,
    ROBOT_DEFAULT_TOPIC,
    CollectionResult,
    CommandSampler,
    RandomSampler,
    collect,
    read_robot_default,
    sample_commands_at,
)
from face_retarget.data.dataset import (
    NO_TEST_SPLIT,
    PAPER_SPLIT,
    CollectionData,
    check_split_ratios,
    load_collection_bag,
    load_collections,
    model_split_indices,
    recorded_split,
    split_indices,
)
from face_retarget.data.livelink import (
    LiveLinkFormatError,
    LiveLinkPacket,
    Recording,
    encode_livelink_packet,
    parse_livelink_packet,
    read_gesichter,
    read_livelink_csv,
    read_take,
    recording_from_capture,
)

__all__ = [
    'COLLECT_SETTLE_MODES',
    'COMMANDS_TOPIC',
    'NO_TEST_SPLIT',
    'OBSERVED_TOPIC',
    'PAPER_SPLIT',
    'RAW_TOPIC',
    'ROBOT_DEFAULT_TOPIC',
    'BagError',
    'BagSpaceError',
    'CollectionData',
    'CollectionResult',
    'CommandSampler',
    'LiveLinkFormatError',
    'LiveLinkPacket',
    'RandomSampler',
    'Recording',
    'SplitBagWriter',
    'Topic',
    'bag_custom_data',
    'bag_topics',
    'check_split_ratios',
    'collect',
    'decode_multiarray',
    'encode_livelink_packet',
    'encode_multiarray',
    'iter_messages',
    'load_collection_bag',
    'load_collections',
    'model_split_indices',
    'parse_livelink_packet',
    'read_gesichter',
    'read_livelink_csv',
    'read_metadata',
    'read_multiarray_topic',
    'read_robot_default',
    'read_take',
    'recorded_split',
    'recording_from_capture',
    'sample_commands_at',
    'split_indices',
    'write_bag',
]
