"""Dead outputs (saturated on every training sample while their targets vary) and their refit."""

from pathlib import Path

import numpy as np
import pytest
import torch
from support.small_data import small_collection

import face_retarget.method.training as training
from face_retarget.cli.train import print_training_summary
from face_retarget.face.arkit import ARKIT_NAMES
from face_retarget.method.model import SurrogateMLP
from face_retarget.method.saturation import DEAD_OUTPUT_MAE, dead_outputs, refit_dead_outputs
from face_retarget.method.training import SplitData, TrainConfig, fit_model, train_network

FAST = TrainConfig(hidden=32, depth=2, lr=3e-3, batch=64, max_epochs=15)


def _kill(model: SurrogateMLP, j: int, bias: float = -10.0) -> None:
    with torch.no_grad():
        model.output.weight[j] = 0.0
        model.output.bias[j] = bias


@pytest.fixture(scope='module')
def trained():
    """A surrogate of a small collection, its split rows, and the blendshape that is most
    often far from 0 (a dead output there costs the most)."""
    data = small_collection()
    split = SplitData.from_collection(data, seed=0)
    torch.manual_seed(0)
    model = SurrogateMLP(data.robot.num_actuators, 52, FAST.hidden, FAST.depth)
    rows = (split.x[split.train], split.y[split.train], split.x[split.val], split.y[split.val])
    model = train_network(model, *rows, FAST).model
    moving = data.robot.blendshape_indices
    j = int(moving[np.argmax(split.y[split.train][:, moving].mean(axis=0))])
    return model, rows, j


def _copy(model: SurrogateMLP) -> SurrogateMLP:
    twin = SurrogateMLP(**model.config)
    twin.load_state_dict(model.state_dict())
    return twin.eval()


def test_an_output_saturated_on_every_sample_is_dead_only_where_its_targets_differ(trained):
    model, (x, y, _, _), j = trained
    model = _copy(model)
    assert dead_outputs(model, x, y) == []
    _kill(model, j)                     # predicts 0 where the targets vary
    _kill(model, j + 1, bias=10.0)      # predicts 1
    found = dict(dead_outputs(model, x, y))
    assert found[j] == 0.0 and found.get(j + 1) == 1.0
    # A shape the face does not make: its targets are read-out noise around the constant.
    quiet = y.copy()
    quiet[:, j] = np.abs(np.random.default_rng(0).normal(0.0, DEAD_OUTPUT_MAE / 4, len(y)))
    assert j not in dict(dead_outputs(model, x, quiet))
    with pytest.raises(ValueError, match='no training inputs'):
        dead_outputs(model, x[:0], y[:0])


def test_a_dead_output_is_refit_and_every_other_output_keeps_its_predictions(trained):
    model, rows, j = trained
    model = _copy(model)
    _kill(model, j)
    x_val = torch.as_tensor(rows[2], dtype=torch.float32)
    with torch.no_grad():
        before = model(x_val).numpy()
    records = refit_dead_outputs(model, rows, FAST, train_network, seed=0)
    with torch.no_grad():
        after = model(x_val).numpy()
    assert [(r.index, r.level, r.kept) for r in records] == [(j, 0.0, True)]
    record = records[0]
    assert record.val_mae_dead == pytest.approx(np.abs(rows[3][:, j]).mean())
    assert record.val_mae_refit < 0.5 * record.val_mae_dead
    assert record.val_mae_refit == pytest.approx(np.abs(after[:, j] - rows[3][:, j]).mean(),
                                                 rel=1e-5)
    others = np.arange(52) != j
    np.testing.assert_array_equal(after[:, others], before[:, others])
    assert dead_outputs(model, rows[0], rows[1]) == []
    assert record.as_metadata()['kept'] is True and 1 <= record.epochs <= FAST.max_epochs


def test_a_model_without_a_dead_output_is_left_exactly_as_it_was(trained):
    model, rows, _ = trained
    twin = _copy(model)
    assert refit_dead_outputs(twin, rows, FAST, train_network) == []
    for name, value in model.state_dict().items():
        assert torch.equal(twin.state_dict()[name], value)


def test_a_refit_that_validates_worse_than_the_constant_is_not_kept(trained):
    """Targets that vary in training but sit at the constant in validation: the constant was
    right there, so the dead row stays."""
    model, (x, y, xv, yv), j = trained
    model = _copy(model)
    _kill(model, j)
    y_val = yv.copy()
    y_val[:, j] = 0.0
    saved = model.output.weight[j].clone()
    (record,) = refit_dead_outputs(model, (x, y, xv, y_val), FAST, train_network)
    assert not record.kept and record.val_mae_dead == 0.0 < record.val_mae_refit
    assert torch.equal(model.output.weight[j], saved) and float(model.output.bias[j].detach()) == -10.0


def test_fit_model_refits_a_dead_output_of_the_kept_surrogate_and_records_it(monkeypatch,
                                                                             capsys):
    """The real training, with one output of its kept surrogate killed on the way out:
    fit_model repairs it before the model file is made, and says so in its metadata."""
    data = small_collection()
    moving = data.robot.blendshape_indices
    real = training.train_surrogate
    killed: list[int] = []

    def train_then_kill(split, *args, **kwargs):
        best, grid = real(split, *args, **kwargs)
        j = int(moving[np.argmax(split.y[split.train][:, moving].mean(axis=0))])
        _kill(best.model, j)
        killed.append(j)
        return best, grid

    monkeypatch.setattr(training, 'train_surrogate', train_then_kill)
    bundle = fit_model(data, [FAST], [FAST], seed=0)
    (j,) = killed
    (record,) = bundle.metadata['training']['dead_outputs']
    assert record['index'] == j and record['name'] == ARKIT_NAMES[j] and record['kept']
    assert record['val_mae_refit'] < 0.5 * record['val_mae_dead']
    train_set = bundle.extra_state['train_set']
    assert dead_outputs(bundle.surrogate, train_set['x'].numpy(), train_set['y'].numpy()) == []
    assert bundle.metadata['inverse_nn']['dead_outputs'] == []
    bundle.metadata['training'].update(seconds=1.0, threads=1)   # as `train` adds them
    print_training_summary(bundle, Path('model.pt'))
    assert (f'dead output {ARKIT_NAMES[j]} (predicted 0 on every training sample): refit, '
            f"validation MAE {record['val_mae_dead']:.4f} -> {record['val_mae_refit']:.4f}, "
            'kept') in capsys.readouterr().out
