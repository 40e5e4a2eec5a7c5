"""Model files are data, not code, through the optimiser node itself: a file carrying a pickle
payload and one with wrong tensor shapes make the node refuse to start with one line, exit 1,
and the payload never runs."""

from __future__ import annotations

import numpy as np
import torch
from support import NodeProcess

from face_retarget.method.model import MODEL_FORMAT, ModelBundle, SurrogateMLP, save_model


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
        proc.proc.wait(90)
        out = proc.output().strip()
        assert proc.proc.returncode == 1, out
        assert 'Traceback' not in out and out.startswith('optimiser: cannot start:'), out
    assert len(procs['evil'].output().strip().splitlines()) == 1
    assert 'not a loadable model file' in procs['evil'].output()
    # torch's own wording follows on a second line; the first says what and where.
    wrong_out = procs['wrong'].output()
    assert f'{wrong}: malformed model file' in wrong_out.splitlines()[0]
    assert 'size mismatch for input.weight' in wrong_out
    assert not marker.exists(), 'the pickle payload ran'
