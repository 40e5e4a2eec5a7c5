"""Model files are data, not code: pickles are refused unrun; wrong shapes or robots refused."""

import pickle

import numpy as np
import pytest
import torch

from face_retarget.face.robot import load_robot, robot_from_yaml
from face_retarget.method.model import (
    MODEL_FORMAT,
    ModelBundle,
    ModelFileError,
    SurrogateMLP,
    load_model,
    save_model,
)

ROBOT = load_robot()


def bundle(hidden=16, depth=1):
    torch.manual_seed(0)
    return ModelBundle(SurrogateMLP(ROBOT.num_actuators, hidden=hidden, depth=depth), ROBOT,
                       np.full(52, 0.05), metadata={'note': 'test'})


def test_round_trip(tmp_path):
    path = tmp_path / 'm.pt'
    original = bundle()
    save_model(path, original)
    loaded = load_model(path, robot=ROBOT)
    x = torch.rand(4, ROBOT.num_actuators) * 2 - 1
    torch.testing.assert_close(loaded.surrogate(x), original.surrogate(x))
    np.testing.assert_array_equal(loaded.robot_default, original.robot_default)
    assert loaded.robot.fingerprint() == ROBOT.fingerprint()
    assert loaded.metadata['note'] == 'test'
    assert loaded.metadata['blendshape_names'][17] == 'jawOpen'
    assert not (tmp_path / 'm.pt.tmp').exists()


class _CreatesFile:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (open, (self.target, 'w'))


def test_pickle_payload_is_refused_without_running(tmp_path):
    marker = tmp_path / 'pwned'
    path = tmp_path / 'evil.pt'
    torch.save({'format': MODEL_FORMAT, 'payload': _CreatesFile(str(marker))}, path)
    with pytest.raises(ModelFileError, match='not a loadable model file'):
        load_model(path)
    assert not marker.exists()
    # A raw pickle stream (not a torch zip) too.
    path.write_bytes(pickle.dumps(_CreatesFile(str(marker))))
    with pytest.raises(ModelFileError):
        load_model(path)
    assert not marker.exists()


def test_corrupt_and_foreign_files(tmp_path):
    good = tmp_path / 'm.pt'
    save_model(good, bundle())
    cut = tmp_path / 'cut.pt'
    cut.write_bytes(good.read_bytes()[:500])
    with pytest.raises(ModelFileError, match='not a loadable model file'):
        load_model(cut)
    other = tmp_path / 'other.pt'
    torch.save({'weights': torch.zeros(3)}, other)
    with pytest.raises(ModelFileError, match='not a face_retarget model file'):
        load_model(other)
    with pytest.raises(ModelFileError, match='no such model file'):
        load_model(tmp_path / 'missing.pt')


def test_wrong_shapes_are_refused(tmp_path):
    path = tmp_path / 'm.pt'
    save_model(path, bundle())
    payload = torch.load(path, weights_only=True)
    payload['surrogate']['input.weight'] = torch.zeros(16, 7)
    torch.save(payload, path)
    with pytest.raises(ModelFileError, match='malformed model file'):
        load_model(path)


def test_model_for_another_robot_is_refused(tmp_path):
    path = tmp_path / 'm.pt'
    save_model(path, bundle())
    other = robot_from_yaml(ROBOT.to_yaml().replace('name: nikola', 'name: nikola_mk2'))
    with pytest.raises(ModelFileError, match=r"model is for robot 'nikola'.*not 'nikola_mk2'"):
        load_model(path, robot=other)
