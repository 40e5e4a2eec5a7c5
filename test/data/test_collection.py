"""Collection into split bags: round trip, metadata, resume without loss or duplicates."""

import numpy as np
import pytest

from face_retarget.data.bagio import (
    BagError,
    SplitBagWriter,
    Topic,
    bag_custom_data,
    bag_topics,
    encode_multiarray,
    iter_messages,
    read_metadata,
)
from face_retarget.data.collection import (
    COMMANDS_TOPIC,
    OBSERVED_TOPIC,
    ROBOT_DEFAULT_TOPIC,
    collect,
    sample_commands_at,
)
from face_retarget.data.dataset import (
    NO_TEST_SPLIT,
    load_collection_bag,
    load_collections,
    model_split_indices,
    split_indices,
)
from face_retarget.face.robot import load_robot, robot_from_yaml
from face_retarget.face.sim import make_virtual_face

ROBOT = load_robot()


class FlakyFace:
    """The virtual face that dies after a number of reads, like a robot link dropping."""

    def __init__(self, fail_after):
        self.inner = make_virtual_face(ROBOT, seed=1)
        self.calls = 0
        self.fail_after = fail_after

    def observe(self, commands):
        self.calls += 1
        if self.calls > self.fail_after:
            raise ConnectionError('link to the robot lost')
        return self.inner.observe(commands)


def test_round_trip(tmp_path):
    out = tmp_path / 'bag'
    result = collect(make_virtual_face(ROBOT), ROBOT, out, 250, seed=4, checkpoint_every=100)
    assert result.samples == 250 and result.complete
    data = load_collection_bag(out)
    np.testing.assert_array_equal(data.commands, sample_commands_at(ROBOT, 4, 0, 250))
    assert data.observed.shape == (250, 52)
    assert data.robot.fingerprint() == ROBOT.fingerprint()
    assert data.seed == 4
    assert data.robot_default.max() > 0.1
    assert not ROBOT.violations(data.commands).any()
    targets = data.targets
    assert targets.min() >= 0 and targets.max() <= 1
    assert bag_topics(out) == {COMMANDS_TOPIC: 250, OBSERVED_TOPIC: 250, ROBOT_DEFAULT_TOPIC: 1}


def test_metadata_is_rosbag2_v9_split_bag(tmp_path):
    out = tmp_path / 'bag'
    collect(make_virtual_face(ROBOT), ROBOT, out, 120, seed=0, checkpoint_every=50)
    meta = read_metadata(out)
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap']
    assert [f['message_count'] for f in meta['files']] == [101, 100, 40]
    assert meta['message_count'] == 241
    for topic in meta['topics_with_message_count']:
        assert topic['topic_metadata']['type'] == 'std_msgs/msg/Float32MultiArray'
        assert topic['topic_metadata']['type_description_hash'].startswith('RIHS01_')
        assert topic['topic_metadata']['serialization_format'] == 'cdr'
    files_end = max(f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                    for f in meta['files'])
    assert meta['starting_time']['nanoseconds_since_epoch'] + meta['duration']['nanoseconds'] == files_end
    custom = bag_custom_data(out)
    assert custom['seed'] == '0' and custom['complete'] == 'true'
    assert robot_from_yaml(custom['robot_description']).fingerprint() == ROBOT.fingerprint()
    stamps = [s for _, s, _ in iter_messages(out, [COMMANDS_TOPIC])]
    assert stamps == sorted(stamps) and len(set(stamps)) == 120


def test_resume_after_interruption_loses_and_repeats_nothing(tmp_path):
    out = tmp_path / 'bag'
    with pytest.raises(ConnectionError):
        collect(FlakyFace(fail_after=3), ROBOT, out, 500, seed=9, checkpoint_every=100)
    # Reads: 1 robot default + 2 chunks committed before the third chunk's read failed.
    assert bag_custom_data(out)['samples_committed'] == '200'
    assert bag_custom_data(out)['complete'] == 'false'
    assert load_collection_bag(out).commands.shape[0] == 200
    with pytest.raises(BagError, match='already exists'):
        collect(make_virtual_face(ROBOT), ROBOT, out, 500, seed=9)
    result = collect(make_virtual_face(ROBOT), ROBOT, out, 500, seed=9, resume=True)
    assert result.new_samples == 300 and result.samples == 500 and result.complete
    data = load_collection_bag(out)
    # Exactly the commands an uninterrupted collection draws, each once.
    np.testing.assert_array_equal(data.commands, sample_commands_at(ROBOT, 9, 0, 500))
    assert bag_topics(out)[ROBOT_DEFAULT_TOPIC] == 1


def test_orphan_segment_from_a_crash_is_removed(tmp_path):
    out = tmp_path / 'bag'
    collect(make_virtual_face(ROBOT), ROBOT, out, 100, seed=2, checkpoint_every=100)
    # A crash after the segment file was moved in but before metadata.yaml listed it.
    (out / 'bag_1.mcap').write_bytes(b'half a file')
    (out / '.staging').mkdir()
    result = collect(make_virtual_face(ROBOT), ROBOT, out, 150, seed=2, resume=True)
    assert result.samples == 150
    assert sorted(p.name for p in out.iterdir()) == ['bag_0.mcap', 'bag_1.mcap', 'metadata.yaml']
    np.testing.assert_array_equal(
        load_collection_bag(out).commands, sample_commands_at(ROBOT, 2, 0, 150))


def test_resume_refuses_other_robot_or_seed(tmp_path):
    out = tmp_path / 'bag'
    collect(make_virtual_face(ROBOT), ROBOT, out, 10, seed=1)
    with pytest.raises(BagError, match='seed 1, not 2'):
        collect(make_virtual_face(ROBOT), ROBOT, out, 20, seed=2, resume=True)
    other = robot_from_yaml(ROBOT.to_yaml().replace('name: nikola', 'name: nikola2').replace(
        'max: 255.0', 'max: 200.0', 1))
    with pytest.raises(BagError, match='refusing to mix'):
        collect(make_virtual_face(other), other, out, 20, seed=1, resume=True)


def test_not_a_bag_and_wrong_bag(tmp_path):
    with pytest.raises(BagError, match='not a bag'):
        load_collection_bag(tmp_path)
    (tmp_path / 'metadata.yaml').write_text('::: not yaml')
    with pytest.raises(BagError, match=r'malformed metadata\.yaml'):
        load_collection_bag(tmp_path)
    plain = tmp_path / 'plain'
    writer = SplitBagWriter(plain, [Topic('blendshapes/raw')])
    writer.write('blendshapes/raw', 1, encode_multiarray(np.zeros(52), 'blendshapes'))
    writer.close()
    with pytest.raises(BagError, match='not a collection bag'):
        load_collection_bag(plain)


def test_several_bags_and_split(tmp_path):
    a, b = tmp_path / 'a', tmp_path / 'b'
    collect(make_virtual_face(ROBOT, seed=0), ROBOT, a, 60, seed=0)
    collect(make_virtual_face(ROBOT, seed=1), ROBOT, b, 40, seed=1)
    data = load_collections([a, b])
    assert len(data) == 100 and data.sources == (str(a), str(b))
    train, val, test = split_indices(len(data), seed=0)
    assert (len(train), len(val), len(test)) == (80, 10, 10)
    assert len(set(train) | set(val) | set(test)) == 100
    again = split_indices(len(data), seed=0)
    for x, y in zip((train, val, test), again):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(split_indices(len(data), seed=1)[2], test)


def test_a_split_without_test_samples_trains_on_nine_tenths():
    train, val, test = split_indices(100, seed=0, ratios=NO_TEST_SPLIT)
    assert (len(train), len(val), len(test)) == (90, 10, 0)
    assert sorted(set(train) | set(val)) == list(range(100))
    for bad in ((8, 0, 2), (0, 1, 1), (8, 1, -1), (float('nan'), 1, 1)):
        with pytest.raises(ValueError, match='split ratios must be'):
            split_indices(100, seed=0, ratios=bad)


def test_a_models_split_is_re_created_from_its_recorded_seed_and_ratios():
    def same(a, b):
        return all(np.array_equal(x, y) for x, y in zip(a, b))

    recorded = {'split_seed': 3, 'split_ratios': [9.0, 1.0, 0.0]}
    assert same(model_split_indices(recorded, 100), split_indices(100, 3, NO_TEST_SPLIT))
    # an explicit seed wins over the recorded one; the ratios stay the model's
    assert same(model_split_indices(recorded, 100, split_seed=5),
                split_indices(100, 5, NO_TEST_SPLIT))
    # a file from before either was recorded: seed 0, the paper's 8:1:1
    assert same(model_split_indices({}, 100), split_indices(100, 0))
