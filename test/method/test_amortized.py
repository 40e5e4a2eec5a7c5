"""Amortized retargeting: trained through the frozen surrogate, valid output, stored in the model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support.speed_helpers import quick_model

from face_retarget.cli import main
from face_retarget.data.dataset import load_collection_bag, split_indices
from face_retarget.face import arkit
from face_retarget.method.amortized import (
    AmortizedError,
    InverseMLP,
    amortized_methods,
    amortized_refine_solve,
    amortized_solve,
    attach_amortized,
    has_amortized,
    load_amortized,
)
from face_retarget.method.amortized_training import blendshape_weights, human_like_targets, train_amortized
from face_retarget.method.model import load_model, save_model
from face_retarget.method.solver.objective import surrogate_distance


@pytest.fixture(scope='module')
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp('amortized')
    model_path, bag = quick_model(out, samples=500, epochs=25)
    data = load_collection_bag(bag)
    train, val, test = split_indices(len(data), 0)
    return {'model': model_path, 'bag': bag, 'targets': data.targets, 'train': train,
            'val': val, 'test': test, 'dir': out}


@pytest.fixture(scope='module')
def trained(small):
    bundle = load_model(small['model'])
    before = {k: v.clone() for k, v in bundle.surrogate.state_dict().items()}
    t = small['targets']
    untrained = InverseMLP(bundle.robot.num_actuators, hidden=32, depth=1)
    result = train_amortized(bundle, t[small['train']], val_targets=t[small['val']], steps=400,
                             batch=64, hidden=32, depth=1, lr=3e-3, eval_every=50, seed=1)
    attach_amortized(bundle, result)
    return {'bundle': bundle, 'result': result, 'before': before, 'untrained': untrained}


def test_training_lowers_the_surrogate_distance_and_keeps_the_surrogate_frozen(small, trained):
    bundle, result = trained['bundle'], trained['result']
    test_t = small['targets'][small['test']]
    mask = bundle.robot.blendshape_mask
    with torch.no_grad():
        x_untrained = trained['untrained'](torch.as_tensor(test_t, dtype=torch.float32)).numpy()
    d_untrained = surrogate_distance(bundle.surrogate, x_untrained, test_t, mask).mean()
    rest = np.repeat(bundle.robot.normalise(bundle.robot.rest)[None], len(test_t), 0)
    d_rest = surrogate_distance(bundle.surrogate, rest, test_t, mask).mean()
    d_trained = surrogate_distance(bundle.surrogate, amortized_solve(bundle, test_t), test_t, mask).mean()
    assert d_trained < 0.7 * d_untrained and d_trained < 0.95 * d_rest
    for key, value in bundle.surrogate.state_dict().items():
        assert torch.equal(value, trained['before'][key]), key
    assert all(p.requires_grad for p in bundle.surrogate.parameters())   # flags restored
    history = result.info['history']
    assert history[-1]['step'] == 400 and 'val_distance' in history[0]
    assert result.info['best_val_distance'] == min(h['val_distance'] for h in history)


def test_output_is_valid_normalised_commands(small, trained):
    bundle = trained['bundle']
    t = small['targets'][small['test']]
    for batch in (t[:1], t[0], t):
        x = amortized_solve(bundle, batch)
        assert x.shape == (np.atleast_2d(batch).shape[0], bundle.robot.num_actuators)
        assert np.isfinite(x).all() and np.abs(x).max() <= 1.0
    # out-of-range input is clipped to [0, 1] like the solver does
    np.testing.assert_allclose(amortized_solve(bundle, t[:3] + 5.0),
                               amortized_solve(bundle, np.ones((3, 52))))
    methods = amortized_methods(bundle, refine_steps=5)
    assert set(methods) == {'amortized', 'amortized_refine'}
    for method in methods.values():
        commands = method(t[:20])
        assert commands.dtype == np.int64 and commands.shape == (20, bundle.robot.num_actuators)
        assert not bundle.robot.violations(commands).any()


def test_refinement_starts_from_the_network_and_improves_it(small, trained):
    bundle = trained['bundle']
    t = small['targets'][small['test']]
    mask = bundle.robot.blendshape_mask
    x0 = amortized_solve(bundle, t)
    np.testing.assert_allclose(amortized_refine_solve(bundle, t, steps=0), np.clip(x0, -1, 1), atol=1e-6)
    x = amortized_refine_solve(bundle, t, steps=30, lr=0.01)
    assert surrogate_distance(bundle.surrogate, x, t, mask).mean() < \
        surrogate_distance(bundle.surrogate, x0, t, mask).mean()
    one = amortized_refine_solve(bundle, t[:1], steps=30, lr=0.01, kernel='reference')
    np.testing.assert_allclose(one, x[:1], atol=1e-4)


def test_the_network_round_trips_through_the_model_file(small, trained, tmp_path):
    bundle = trained['bundle']
    path = tmp_path / 'with_amortized.pt'
    save_model(path, bundle)
    loaded = load_model(path)
    assert has_amortized(loaded)
    assert loaded.metadata['amortized']['architecture'] == trained['result'].net.config
    t = small['targets'][small['test']][:10]
    np.testing.assert_allclose(amortized_solve(loaded, t), amortized_solve(bundle, t), atol=1e-6)
    assert load_amortized(loaded) is load_amortized(loaded)           # built once


def test_missing_or_broken_network_is_a_clear_error(small):
    bundle = load_model(small['model'])
    assert not has_amortized(bundle)
    with pytest.raises(AmortizedError, match=r'no amortized network.*train-amortized'):
        amortized_solve(bundle, np.zeros((1, 52)))
    bundle.extra_state['amortized'] = {'nonsense': torch.zeros(2)}
    bundle.metadata['amortized'] = {'architecture': {'num_actuators': 32, 'hidden': 8, 'depth': 1}}
    with pytest.raises(AmortizedError, match='malformed'):
        amortized_solve(bundle, np.zeros((1, 52)))


def test_bad_targets_are_refused(trained):
    bundle = trained['bundle']
    with pytest.raises(ValueError, match=r'shape \(N, 52\)'):
        amortized_solve(bundle, np.zeros((2, 51)))
    with pytest.raises(ValueError, match='NaN'):
        amortized_solve(bundle, np.full((1, 52), np.nan))
    with pytest.raises(ValueError, match=r'\(N, 52\)'):
        train_amortized(bundle, np.zeros((4, 10)), steps=1)
    with pytest.raises(ValueError, match='synthetic_fraction'):
        train_amortized(bundle, np.zeros((4, 52)), steps=1, synthetic_fraction=2.0)


def test_human_like_targets_are_sparse_symmetric_and_seeded(small):
    train_t = small['targets'][small['train']]
    a = human_like_targets(train_t, 300, np.random.default_rng(3))
    b = human_like_targets(train_t, 300, np.random.default_rng(3))
    assert a.shape == (300, 52) and np.array_equal(a, b)
    assert a.min() >= 0.0 and a.max() <= 1.0
    # the sparse third: rows with at most 12 active shapes exist, and they are mostly symmetric
    active = (a > 0).sum(axis=1)
    sparse = a[active <= 12]
    assert len(sparse) >= 80
    left = arkit.blendshape_index('mouthSmileLeft')
    right = arkit.blendshape_index('mouthSmileRight')
    both = ((sparse[:, left] > 0) & (sparse[:, right] > 0)).sum()
    one = ((sparse[:, left] > 0) ^ (sparse[:, right] > 0)).sum()
    assert both > one
    with pytest.raises(ValueError, match='train_targets'):
        human_like_targets(np.zeros((0, 52)), 5, np.random.default_rng(0))


def test_weights_follow_the_robot_blendshapes(trained):
    w = blendshape_weights(trained['bundle'])
    assert w.shape == (52,) and np.isclose(w.sum(), 1.0)


def test_train_amortized_command_adds_the_network_to_the_model(small, tmp_path, capsys):
    out = tmp_path / 'extended.pt'
    args = ['train-amortized', '--model', str(small['model']), '--bags', str(small['bag']),
            '--out', str(out), '--steps', '30', '--batch', '32', '--hidden', '16', '--depth', '1',
            '--quiet']
    assert main(args) == 0
    assert 'validation surrogate distance' in capsys.readouterr().out
    bundle = load_model(out)
    assert has_amortized(bundle) and bundle.metadata['amortized']['steps'] == 30
    assert amortized_solve(bundle, np.zeros((2, 52))).shape == (2, 32)
    assert not has_amortized(load_model(small['model']))              # --out left the input alone
    # a second run refuses to overwrite without --replace, and says so in one line
    assert main(['train-amortized', '--model', str(out), '--bags', str(small['bag']),
                 '--steps', '5', '--quiet']) == 2
    err = capsys.readouterr().err
    assert 'already has an amortized network' in err and err.count('\n') == 1
    assert main(['train-amortized', '--model', str(tmp_path / 'missing.pt'),
                 '--bags', str(small['bag']), '--quiet']) == 2
    assert 'no such model file' in capsys.readouterr().err


def test_train_amortized_uses_the_surrogates_recorded_split_seed(small, tmp_path):
    # A surrogate split with seed 3: the network must train on that split's training targets,
    # never on its test targets (split seed 0 would hold some of them).
    bundle = load_model(small['model'])
    bundle.metadata['training']['split_seed'] = 3
    seeded = tmp_path / 'seed3.pt'
    save_model(seeded, bundle)
    assert main(['train-amortized', '--model', str(seeded), '--bags', str(small['bag']),
                 '--steps', '5', '--batch', '16', '--hidden', '8', '--depth', '1', '--quiet']) == 0
    assert load_model(seeded).metadata['amortized']['split_seed'] == 3


def test_differentiable_skin_constraint_matches_the_robots():
    from face_retarget.face.robot import load_robot
    from face_retarget.method.amortized import skin_constraint_normalised

    robot = load_robot()
    rng = np.random.default_rng(0)
    commands = rng.uniform(robot.lower, robot.upper, size=(200, robot.num_actuators))
    expected = robot.skin_constraint(commands)
    got = skin_constraint_normalised(
        torch.as_tensor(robot.normalise(commands)), robot.antagonistic_pairs).numpy()
    np.testing.assert_allclose(robot.denormalise(got), expected, atol=1e-6)
    assert not robot.violations(robot.denormalise(got)).any()


def test_train_amortized_trains_on_the_surrogates_recorded_split_ratios(small, tmp_path, capsys):
    # A surrogate trained 9:1:0 validated on the last tenth of its permutation; the paper
    # split's validation tenth lies inside its training samples. The network keeps to the
    # surrogate's own split, so it validates where the surrogate did.
    from face_retarget.method.amortized_training import surrogate_split

    bundle = load_model(small['model'])
    bundle.metadata['training']['split_ratios'] = [9.0, 1.0, 0.0]
    n = len(small['targets'])
    train, val = surrogate_split(bundle, n, 0)
    expected = split_indices(n, 0, (9.0, 1.0, 0.0))
    assert np.array_equal(train, expected[0]) and np.array_equal(val, expected[1])
    assert not np.array_equal(val, small['val'])
    ninety = tmp_path / 'ninety.pt'
    save_model(ninety, bundle)
    assert main(['train-amortized', '--model', str(ninety), '--bags', str(small['bag']),
                 '--steps', '5', '--batch', '16', '--hidden', '8', '--depth', '1', '--quiet']) == 0
    out = capsys.readouterr().out
    assert f'trained on {train.size} targets' in out and f'on {val.size} targets' in out
    assert train.size > small['train'].size
