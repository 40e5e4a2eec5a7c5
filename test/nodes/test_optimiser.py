"""The `optimiser` node refusing to start, in one line and exit 1: a model for another robot, a
method the model cannot do, and model files that are not data (a pickle payload, wrong
shapes: the payload never runs). Solving in a graph is in test_filters and test_graph."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support import NodeProcess, assert_clean_exit

from face_retarget.method.model import MODEL_FORMAT, ModelBundle, SurrogateMLP, save_model

pytestmark = pytest.mark.process


def test_optimiser_refuses_a_model_for_another_robot(ros_domain, trained_model, tmp_path):
    other = tmp_path / 'other.yaml'
    other.write_text('name: tiny\nactuators:\n  - {name: a, min: 0, max: 255, rest: 0}\n'
                     '  - {name: b, min: 0, max: 255, rest: 0}\n')
    proc = NodeProcess('optimiser', ros_domain, {'model': str(trained_model), 'robot': str(other)},
                       log_dir=tmp_path)
    code, out = proc.wait(60)
    assert_clean_exit('optimiser', code, out, expected=1)
    assert 'cannot start' in out and "model is for robot 'nikola'" in out and "not 'tiny'" in out


@pytest.mark.parametrize('params, message', [
    ({'method': 'amortized'}, 'has no amortized network'),
    ({'method': 'guess'}, "method 'guess' is not one of ('auto', 'adam'"),
])
def test_optimiser_refuses_a_method_the_model_cannot_do(ros_domain, trained_model, tmp_path,
                                                        params, message):
    proc = NodeProcess('optimiser', ros_domain, {'model': str(trained_model), **params},
                       log_dir=tmp_path)
    code, out = proc.wait(60)
    assert_clean_exit('optimiser', code, out, expected=1)
    assert message in out


class _CreatesFile:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (open, (self.target, 'w'))


def test_optimiser_refuses_pickle_payloads_and_wrong_shapes(ros_domain, robot, tmp_path):
    marker = tmp_path / 'pwned'
    evil = tmp_path / 'evil.pt'
    torch.save({'format': MODEL_FORMAT, 'payload': _CreatesFile(str(marker))}, evil)
    wrong = tmp_path / 'wrong.pt'
    save_model(wrong, ModelBundle(SurrogateMLP(robot.num_actuators, hidden=16, depth=1), robot,
                                  np.full(52, 0.05)))
    payload = torch.load(wrong, weights_only=True)
    payload['surrogate']['input.weight'] = torch.zeros(16, 7)
    torch.save(payload, wrong)
    procs = {name: NodeProcess('optimiser', ros_domain, {'model': str(path)}, log_dir=tmp_path)
             for name, path in (('evil', evil), ('wrong', wrong))}
    for proc in procs.values():
        code, out = proc.wait(90)
        assert_clean_exit('optimiser', code, out, expected=1)
        assert out.strip().startswith('optimiser: cannot start:'), out
    assert len(procs['evil'].output().strip().splitlines()) == 1
    assert 'not a loadable model file' in procs['evil'].output()
    # torch's own wording follows on a second line; the first says what and where.
    wrong_out = procs['wrong'].output()
    assert f'{wrong}: malformed model file' in wrong_out.splitlines()[0]
    assert 'size mismatch for input.weight' in wrong_out
    assert not marker.exists(), 'the pickle payload ran'
