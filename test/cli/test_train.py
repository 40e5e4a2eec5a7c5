"""`face-retarget train` as a user runs it, on the collection bag committed in bags/."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import torch
from support import BAGS, VENV_BIN

from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.dataset import load_collection_bag, split_indices
from face_retarget.method.model import load_model

pytestmark = pytest.mark.process

# Recorded through collector + nikola_driver + virtual_face.
COLLECTION_BAG = BAGS / 'collection_virtual_nikola_400'


def test_committed_collection_bag_trains_a_surrogate(robot, tmp_path):
    """The bag recorded through collector + virtual_face trains with `face-retarget train`."""
    data = load_collection_bag(COLLECTION_BAG)
    assert len(data) >= 300 and data.robot.fingerprint() == robot.fingerprint()
    assert bag_custom_data(COLLECTION_BAG)['face'] == 'ros'
    assert not robot.violations(data.commands).any()
    out = tmp_path / 'model.pt'
    proc = subprocess.run(
        [str(VENV_BIN / 'face-retarget'), 'train', str(COLLECTION_BAG), '--out', str(out),
         '--grid', 'tiny', '--inverse-grid', 'none', '--max-epochs', '60', '--quiet'],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    bundle = load_model(out, robot=robot)
    assert bundle.metadata['training']['sources'] == [str(COLLECTION_BAG.resolve())]
    # Better than predicting the training mean on the held-out validation split.
    train, val, _ = split_indices(len(data), seed=0)
    x = torch.as_tensor(robot.normalise(data.commands[val]), dtype=torch.float32)
    with torch.no_grad():
        model_mae = float(np.abs(bundle.surrogate(x).numpy() - data.targets[val]).mean())
    mean_mae = float(np.abs(data.targets[train].mean(axis=0) - data.targets[val]).mean())
    assert model_mae < 0.6 * mean_mae, (model_mae, mean_mae)
    # The solver's learning rate was chosen on the validation split (the default, auto).
    choice = bundle.metadata['training']['solver_lr_choice']
    rows = {row['lr']: row['surrogate_distance'] for row in choice['rows']}
    assert bundle.metadata['solver']['lr'] == choice['lr'] == min(rows, key=rows.get)
    assert len(rows) > 1 and choice['tuning_targets'] == min(256, val.size)


def test_a_given_solver_lr_is_recorded_as_given_and_a_bad_one_refused(robot, tmp_path, capsys):
    from face_retarget.cli import main

    out = tmp_path / 'model.pt'
    assert main(['train', str(COLLECTION_BAG), '--out', str(out), '--grid', 'tiny',
                 '--inverse-grid', 'none', '--max-epochs', '5', '--solver-lr', '0.07',
                 '--quiet']) == 0
    bundle = load_model(out, robot=robot)
    assert bundle.metadata['solver']['lr'] == 0.07
    assert 'solver_lr_choice' not in bundle.metadata['training']
    with pytest.raises(SystemExit) as exit_info:
        main(['train', str(COLLECTION_BAG), '--out', str(tmp_path / 'b.pt'), '--solver-lr', 'fast'])
    assert exit_info.value.code == 2
    assert "--solver-lr: expected a number or 'auto', got 'fast'" in capsys.readouterr().err


def test_distil_trains_on_pseudo_samples_and_a_negative_count_is_refused(robot, tmp_path, capsys):
    from face_retarget.cli import main

    out = tmp_path / 'model.pt'
    assert main(['train', str(COLLECTION_BAG), '--out', str(out), '--grid', 'tiny',
                 '--inverse-grid', 'none', '--max-epochs', '5', '--solver-lr', '0.07',
                 '--distil', '300', '--teachers', '2', '--quiet']) == 0
    assert 'distillation, 300 pseudo-samples of 2 additive teacher(s): kept ' in capsys.readouterr().out
    record = load_model(out, robot=robot).metadata['training']['distillation']
    assert record['pseudo_samples'] == 300 and record['teachers'] == 2 and record['rounds'] == 2
    assert [m['epochs'] <= 5 for m in record['teacher']['members']] == [True, True]
    for bad, message in ((['--distil', '-3'], '--distil must be 0 or more pseudo-samples, got -3'),
                         (['--distil', '300', '--teachers', '0'], '--teachers must be at least 1, got 0'),
                         (['--distil', '300', '--distil-rounds', '-1'],
                          '--distil-rounds must be 0 or more, got -1')):
        assert main(['train', str(COLLECTION_BAG), '--out', str(tmp_path / 'b.pt'), *bad,
                     '--quiet']) != 0
        assert message in capsys.readouterr().err
        assert not (tmp_path / 'b.pt').exists()


def test_demo_refuses_a_negative_curve_distillation_before_it_collects(tmp_path, capsys):
    from face_retarget.cli import main

    assert main(['demo', '--out', str(tmp_path / 'demo'), '--curve-distil-to', '-1']) != 0
    assert '--curve-distil-to must be 0 or more samples, got -1' in capsys.readouterr().err
    assert not (tmp_path / 'demo').exists()
    # the curves' training options too, before hours of settle study
    for bad, message in ((['--teachers', '0'], '--teachers must be at least 1, got 0'),
                         (['--distil-rounds', '-2'], '--distil-rounds must be 0 or more, got -2'),
                         (['--curve-seeds', '0'], '--curve-seeds must be at least 1, got 0')):
        assert main(['demo', '--out', str(tmp_path / 'demo'), *bad]) != 0
        assert message in capsys.readouterr().err
        assert not (tmp_path / 'demo').exists()


def test_a_split_without_a_test_share_trains_on_nine_tenths_and_tunes_on_its_own_tenth(
        robot, tmp_path, capsys):
    from face_retarget.cli import main
    from face_retarget.method.solver import Retargeter
    from face_retarget.method.solver.tuning import choose_lr

    out = tmp_path / 'model.pt'
    assert main(['train', str(COLLECTION_BAG), '--out', str(out), '--grid', 'tiny',
                 '--inverse-grid', 'none', '--max-epochs', '5', '--split', '9:1:0', '--quiet']) == 0
    data = load_collection_bag(COLLECTION_BAG)
    train, val, test = split_indices(len(data), 0, (9.0, 1.0, 0.0))
    bundle = load_model(out, robot=robot)
    training = bundle.metadata['training']
    assert training['split_ratios'] == [9.0, 1.0, 0.0]
    assert training['split_sizes'] == [train.size, val.size, 0] and test.size == 0
    assert f'{[train.size, val.size, 0]} train/val/test' in capsys.readouterr().out
    # The learning rate was chosen on the 9:1:0 validation tenth, not the paper split's: that
    # tenth lies inside this model's training samples.
    paper_val = split_indices(len(data), 0)[1]
    assert not np.array_equal(val, paper_val)
    again = choose_lr(Retargeter(bundle), data.targets[val])
    recorded = [(row['lr'], row['surrogate_distance']) for row in training['solver_lr_choice']['rows']]
    np.testing.assert_allclose(recorded, again.rows, rtol=1e-6)


@pytest.mark.parametrize('bad, message', [
    ('9:1', "expected three ratios TRAIN:VAL:TEST such as 8:1:1 or 9:1:0, got '9:1'"),
    ('8:one:1', "expected three ratios TRAIN:VAL:TEST such as 8:1:1 or 9:1:0, got '8:one:1'"),
    ('9:0:1', "'9:0:1': training and validation ratios must be above 0, the test ratio 0 or more"),
    ('8:1:-1', "'8:1:-1': training and validation ratios must be above 0"),
])
def test_a_bad_split_is_refused_before_anything_trains(tmp_path, capsys, bad, message):
    from face_retarget.cli import main

    out = tmp_path / 'model.pt'
    with pytest.raises(SystemExit) as exit_info:
        main(['train', str(COLLECTION_BAG), '--out', str(out), '--split', bad, '--quiet'])
    assert exit_info.value.code == 2
    assert f'argument --split: {message}' in capsys.readouterr().err
    assert not out.exists()
