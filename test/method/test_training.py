"""Surrogate training, grid search, the model file round trip and its refusal of other robots."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from support.small_data import small_collection

from face_retarget.face.robot import robot_from_dict
from face_retarget.method.model import ModelFileError, SurrogateMLP, load_model, save_model
from face_retarget.method.solver.retargeter import load_retargeter
from face_retarget.method.training import (
    SplitData,
    TrainConfig,
    fit_model,
    grid_configs,
    grid_search,
    train_network,
    train_surrogate,
)

FAST = TrainConfig(hidden=32, depth=2, lr=3e-3, batch=64, max_epochs=15)


def test_hard_sigmoid_keeps_predictions_in_unit_interval():
    torch.manual_seed(0)
    net = SurrogateMLP(5, 52, hidden=16, depth=2)
    with torch.no_grad():
        for layer in (net.input, net.output):
            layer.weight.mul_(50.0)   # drive the logits far beyond +-3
        out = net(torch.randn(256, 5) * 10.0)
    assert out.min() >= 0.0 and out.max() <= 1.0
    assert (out == 0.0).any() and (out == 1.0).any()   # saturates exactly, as eq. 2 says


def test_training_lowers_the_validation_loss():
    data = small_collection()
    split = SplitData.from_collection(data, seed=0)
    torch.manual_seed(0)
    model = SurrogateMLP(data.robot.num_actuators, 52, FAST.hidden, FAST.depth)
    xv, yv = split.x[split.val], split.y[split.val]
    with torch.no_grad():
        before = torch.nn.functional.smooth_l1_loss(
            model(torch.as_tensor(xv, dtype=torch.float32)), torch.as_tensor(yv, dtype=torch.float32))
    result = train_network(model, split.x[split.train], split.y[split.train], xv, yv, FAST)
    assert result.val_loss < 0.5 * float(before)
    assert result.history[-1][0] < result.history[0][0]      # training loss fell too
    assert 1 <= result.best_epoch <= result.epochs <= FAST.max_epochs
    assert result.val_loss == pytest.approx(min(v for _, v in result.history))


def test_early_stopping_stops_before_max_epochs():
    data = small_collection(200)
    split = SplitData.from_collection(data, seed=0)
    config = replace(FAST, lr=0.0, max_epochs=50, early_stop_patience=3, plateau_patience=1)
    torch.manual_seed(0)
    result = train_network(SurrogateMLP(data.robot.num_actuators, 52, 8, 1),
                           split.x[split.train], split.y[split.train],
                           split.x[split.val], split.y[split.val], config)
    assert result.epochs == 4 and result.best_epoch == 1     # lr 0: never improves


def test_gains_under_one_percent_are_not_progress_so_training_stops_before_the_cap():
    data = small_collection(200)
    split = SplitData.from_collection(data, seed=0)
    # a tiny learning rate: the loss creeps down every epoch, far less than 1% per epoch
    config = replace(FAST, lr=1e-7, max_epochs=12, early_stop_patience=3, plateau_patience=100)
    torch.manual_seed(0)
    result = train_network(SurrogateMLP(data.robot.num_actuators, 52, 8, 1),
                           split.x[split.train], split.y[split.train],
                           split.x[split.val], split.y[split.val], config)
    assert result.epochs == 4 and result.stopped_early
    assert result.best_epoch > 1                   # it was still (barely) improving
    assert result.summary()['stopped'] == 'early stopping'
    loose = replace(config, min_improvement=0.0)   # any gain is progress: runs to the cap
    torch.manual_seed(0)
    capped = train_network(SurrogateMLP(data.robot.num_actuators, 52, 8, 1),
                           split.x[split.train], split.y[split.train],
                           split.x[split.val], split.y[split.val], loose)
    assert capped.epochs == 12 and not capped.stopped_early


@pytest.mark.process  # the worker processes (spawned)
def test_configurations_in_parallel_processes_train_as_they_do_one_by_one():
    data = small_collection(200)
    split = SplitData.from_collection(data, seed=0)
    configs = [replace(FAST, max_epochs=2), replace(FAST, max_epochs=2, hidden=16)]
    _, one = train_surrogate(split, configs, workers=1)
    best, two = train_surrogate(split, configs, workers=2)
    assert [r.config for r in two] == configs
    for a, b in zip(one, two):
        assert b.val_loss == pytest.approx(a.val_loss, rel=1e-5)
        assert (a.epochs, a.best_epoch) == (b.epochs, b.best_epoch)
        for key, value in a.model.state_dict().items():
            torch.testing.assert_close(b.model.state_dict()[key], value)
    assert best is min(two, key=lambda r: r.val_loss)


def test_grids_are_products_over_the_papers_axes():
    from face_retarget.method.grids import GRIDS, describe_grid

    assert describe_grid('small') == 'hidden {128, 256} x depth {3} x lr {0.003} x batch {256}'
    assert len(GRIDS['medium']) == 16 and len(GRIDS['wide']) == 36
    assert {tuple(sorted(c)) for c in GRIDS['medium']} == {('batch', 'depth', 'hidden', 'lr')}


def test_grid_search_keeps_the_lowest_validation_loss():
    data = small_collection()
    split = SplitData.from_collection(data, seed=0)
    configs = [replace(FAST, max_epochs=2, lr=1e-5), replace(FAST, max_epochs=8)]
    best, results = train_surrogate(split, configs)
    assert len(results) == 2
    assert best is min(results, key=lambda r: r.val_loss)
    assert best.config == configs[1]


def test_grid_configs_names():
    assert len(grid_configs('small')) >= 2
    assert len(grid_configs('wide')) > len(grid_configs('small'))
    assert all(c.max_epochs == 7 for c in grid_configs('small', TrainConfig(max_epochs=7)))
    with pytest.raises(ValueError, match='unknown grid'):
        grid_configs('huge')
    with pytest.raises(ValueError, match='empty grid'):
        grid_search([], lambda c: None, (np.zeros(1),) * 4)


def test_model_file_round_trip_keeps_weights_metadata_and_solver(tmp_path):
    data = small_collection()
    bundle = fit_model(data, [FAST], [replace(FAST, max_epochs=3)], seed=5,
                       solver={'init': 'mid', 'lr': 0.1, 'steps': 17, 'projection': 'step'})
    path = tmp_path / 'model.pt'
    save_model(path, bundle)
    loaded = load_model(path, robot=data.robot)
    x = torch.rand(7, data.robot.num_actuators) * 2 - 1
    with torch.no_grad():
        torch.testing.assert_close(loaded.surrogate(x), bundle.surrogate(x))
    training = loaded.metadata['training']
    assert training['split_seed'] == 5 and sum(training['split_sizes']) == 400
    assert training['best']['config']['hidden'] == FAST.hidden
    assert 'val_loss' in training['best'] and training['val_mae'] > 0
    np.testing.assert_allclose(loaded.robot_default, data.robot_default)
    assert loaded.extra_state['train_set']['x'].shape == (320, data.robot.num_actuators)
    assert 'inverse_nn' in loaded.extra_state and 'inverse_nn' in loaded.metadata
    r = load_retargeter(path)
    assert (r.init, r.lr, r.steps, r.projection) == ('mid', 0.1, 17, 'step')


def test_init_seed_changes_the_weights_not_the_split():
    """Training noise is measured with a second initial-weights seed on the same split."""
    data = small_collection()
    config = replace(FAST, max_epochs=2)
    first = fit_model(data, [config], seed=5)
    same = fit_model(data, [config], seed=5, init_seed=5)
    other = fit_model(data, [config], seed=5, init_seed=6)
    assert first.metadata['training']['init_seed'] == 5
    assert other.metadata['training']['init_seed'] == 6
    assert other.metadata['training']['split_seed'] == 5
    np.testing.assert_array_equal(other.extra_state['train_set']['x'],
                                  first.extra_state['train_set']['x'])
    x = torch.rand(7, data.robot.num_actuators) * 2 - 1
    with torch.no_grad():
        torch.testing.assert_close(same.surrogate(x), first.surrogate(x))
        assert not torch.allclose(other.surrogate(x), first.surrogate(x))


def test_model_for_another_robot_is_refused(tmp_path):
    data = small_collection(100)
    path = tmp_path / 'model.pt'
    save_model(path, fit_model(data, [replace(FAST, max_epochs=1)]))
    other = robot_from_dict({'name': 'tiny', 'actuators': [{'name': 'a'}, {'name': 'b'}]})
    with pytest.raises(ModelFileError, match="not 'tiny'"):
        load_model(path, robot=other)
    with pytest.raises(ModelFileError, match="not 'tiny'"):
        load_retargeter(path, robot=other)


def test_bad_solver_settings_in_a_model_file_are_refused(tmp_path):
    data = small_collection(100)
    bundle = fit_model(data, [replace(FAST, max_epochs=1)],
                       solver={'init': 'sideways', 'lr': 0.05, 'steps': 10, 'projection': 'final'})
    path = tmp_path / 'model.pt'
    save_model(path, bundle)
    with pytest.raises(ModelFileError, match=r'bad solver settings.*sideways'):
        load_retargeter(path)
