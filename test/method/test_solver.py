"""The solver: Adam through the surrogate lowers the distance; start strategies; safe output."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from face_retarget.data.collection import read_robot_default
from face_retarget.data.dataset import CollectionData
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.solver.objective import nearest_neighbour_index, surrogate_distance
from face_retarget.method.solver.reference import adam_solve
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import INIT_STRATEGIES
from face_retarget.method.training import SplitData, TrainConfig, fit_model


@pytest.fixture(scope='module')
def setup():
    robot = load_robot()
    face = make_virtual_face(robot, seed=0)
    commands = robot.sample_commands(np.random.default_rng(1), 600)
    data = CollectionData(commands, face.observe(commands), read_robot_default(face, robot),
                          robot, ('memory',), 1)
    torch.manual_seed(0)
    bundle = fit_model(data, [TrainConfig(hidden=48, depth=2, lr=3e-3, batch=64, max_epochs=25)])
    split = SplitData.from_collection(data, 0)
    return Retargeter(bundle, steps=60), split


def test_adam_lowers_the_surrogate_distance_from_its_start(setup):
    r, split = setup
    targets = split.y[split.test][:40]
    idx = r.robot.blendshape_mask
    x0 = np.zeros((40, r.robot.num_actuators))
    before = surrogate_distance(r.surrogate, x0, targets, idx)
    x = r.solve_normalised(targets, x0=x0)
    after = surrogate_distance(r.surrogate, x, targets, idx)
    assert after.mean() < 0.6 * before.mean()
    assert (after <= before + 1e-6).mean() > 0.9


def test_adam_solve_is_deterministic_and_bounded(setup):
    r, split = setup
    targets = torch.as_tensor(split.y[split.test][:10], dtype=torch.float32)
    x0 = torch.full((10, r.robot.num_actuators), 0.9)
    for projection in ('final', 'step'):
        a = adam_solve(r.surrogate, targets, x0, steps=30, lr=0.2, projection=projection)
        b = adam_solve(r.surrogate, targets, x0, steps=30, lr=0.2, projection=projection)
        assert torch.equal(a, b)
        assert a.min() >= -1.0 and a.max() <= 1.0
    with pytest.raises(ValueError, match='projection'):
        adam_solve(r.surrogate, targets, x0, steps=1, projection='sometimes')


def test_solve_returns_safe_integer_commands(setup):
    r, split = setup
    for init in INIT_STRATEGIES:
        commands = replace(r, init=init, steps=10).solve(split.y[split.test][:25])
        assert commands.dtype == np.int64 and commands.shape == (25, r.robot.num_actuators)
        assert not r.robot.violations(commands).any()


def test_start_strategies(setup):
    r, _split = setup
    train_set = r.bundle.extra_state['train_set']
    k = 7
    target = train_set['y'][k:k + 1].numpy()
    np.testing.assert_allclose(r.initial_guess(target, 'nearest'), train_set['x'][k:k + 1].numpy())
    np.testing.assert_allclose(r.initial_guess(3, 'rest'),
                               np.repeat(r.robot.normalise(r.robot.rest)[None], 3, axis=0))
    assert not r.initial_guess(2, 'mid').any()
    with pytest.raises(ValueError, match='needs the targets'):
        r.initial_guess(3, 'nearest')
    with pytest.raises(ValueError, match='no single start'):
        r.initial_guess(3, 'multi')
    with pytest.raises(ValueError, match='init must be one of'):
        replace(r, init='sideways')


def test_multi_start_is_at_least_as_good_as_every_single_start(setup):
    r, split = setup
    targets = split.y[split.test][:30]
    idx = r.robot.blendshape_mask
    multi = surrogate_distance(r.surrogate, replace(r, init='multi', steps=15)
                               .solve_normalised(targets), targets, idx)
    for init in ('rest', 'mid', 'nearest'):
        single = surrogate_distance(r.surrogate, replace(r, init=init, steps=15)
                                    .solve_normalised(targets), targets, idx)
        assert (multi <= single + 1e-6).all()


def test_skin_refine_leaves_at_most_one_side_of_each_pair_active(setup):
    r, split = setup
    targets = split.y[split.test][:30]
    plain = replace(r, init='mid', skin_refine=0.0).solve_normalised(targets)
    refined = replace(r, init='mid', skin_refine=0.5).solve_normalised(targets)
    both = [((plain[:, i] > -1) & (plain[:, j] > -1)).any() for i, j in r.robot.antagonistic_pairs]
    assert any(both)          # unconstrained Adam does use both sides of some pairs
    for i, j in r.robot.antagonistic_pairs:
        assert not ((refined[:, i] > -1) & (refined[:, j] > -1)).any()
    # so the skin constraint no longer changes what the optimiser found (beyond rounding)
    commands = r.to_commands(refined)
    np.testing.assert_array_equal(commands, r.robot.clip(np.rint(r.robot.denormalise(refined))))
    with pytest.raises(ValueError, match='skin_refine'):
        replace(r, skin_refine=1.5)


def test_warm_start_with_zero_steps_returns_the_start(setup):
    r, _ = setup
    x0 = np.linspace(-1.5, 1.5, r.robot.num_actuators)[None, :]
    out = r.solve_normalised(np.zeros((1, 52)), x0=x0, steps=0)
    np.testing.assert_allclose(out, np.clip(x0, -1, 1), atol=1e-6)


def test_bad_targets_are_refused(setup):
    r, _ = setup
    with pytest.raises(ValueError, match=r'shape \(N, 52\)'):
        r.solve(np.zeros((2, 51)))
    bad = np.zeros((1, 52))
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        r.solve(bad)


def test_nearest_neighbour_index_uses_l1_over_selected_columns():
    ref = np.array([[0.0, 0.0, 5.0], [1.0, 1.0, 0.0], [0.4, 0.4, 9.0]])
    q = np.array([[0.45, 0.45, 0.0]])
    assert nearest_neighbour_index(ref, q, np.array([0, 1]))[0] == 2
    assert nearest_neighbour_index(ref, q)[0] == 1


def test_settings_come_from_the_model_file_else_the_paper(setup):
    r, _ = setup
    recorded = r.bundle.metadata['solver']
    fresh = Retargeter(r.bundle)
    assert (fresh.init, fresh.projection, fresh.skin_refine, fresh.steps) == (
        recorded['init'], recorded['projection'], recorded['skin_refine'], recorded['steps'])
    bare = replace(r.bundle, metadata={k: v for k, v in r.bundle.metadata.items() if k != 'solver'})
    paper = Retargeter(bare)
    assert (paper.init, paper.projection, paper.skin_refine, paper.steps) == ('rest', 'final', 0.0, 200)


@pytest.mark.parametrize('init,skin_refine', [('rest', 0.0), ('multi', 0.5), ('nearest', 0.5)])
def test_fast_kernel_gives_the_reference_loops_result(setup, init, skin_refine):
    retargeter, split = setup
    bundle, targets = retargeter.bundle, split.y[split.test][:6]
    fast = Retargeter(bundle, init=init, skin_refine=skin_refine, projection='step', steps=80)
    plain = Retargeter(bundle, init=init, skin_refine=skin_refine, projection='step', steps=80,
                       kernel='reference')
    x_fast, x_plain = fast.solve_normalised(targets), plain.solve_normalised(targets)
    np.testing.assert_allclose(x_fast, x_plain, atol=2e-3)
    with pytest.raises(ValueError, match='kernel must be one of'):
        Retargeter(bundle, kernel='jax')


def test_the_paper_recipe_solves_from_rest_clips_at_the_end_and_picks_its_lr_by_d(setup):
    from face_retarget.method.solver.paper import paper_retargeter

    r, split = setup
    r = replace(r, init='multi', projection='step', skin_refine=0.5)   # the shipped default
    train = split.y[split.train]
    tuning = paper_retargeter(r, train, candidates=(0.003, 0.05, 0.3), limit=24)
    paper = tuning.retargeter
    assert (paper.init, paper.steps, paper.projection, paper.skin_refine) == ('rest', 200, 'final', 0.0)
    assert [lr for lr, _ in tuning.rows] == [0.003, 0.05, 0.3]
    assert tuning.lr == min(tuning.rows, key=lambda row: row[1])[0]
    assert f'lr {tuning.lr:g}, the lowest mean surrogate distance' in tuning.describe()
    # each candidate's d is the plain torch.optim.Adam loop's from the rest pose, clipped once
    pick = np.unique(np.linspace(0, train.shape[0] - 1, 24).round().astype(np.int64))
    targets = torch.as_tensor(train[pick], dtype=torch.float32)
    rest = torch.as_tensor(np.repeat(r.robot.normalise(r.robot.rest)[None], len(pick), 0),
                           dtype=torch.float32)
    mask = torch.as_tensor(r.robot.blendshape_mask)
    for lr, d in tuning.rows:
        with torch.enable_grad():
            x = adam_solve(r.surrogate, targets, rest, steps=200, lr=lr, projection='final',
                           blendshape_mask=mask).numpy()
        expected = surrogate_distance(r.surrogate, np.clip(x, -1, 1), train[pick],
                                      r.robot.blendshape_mask).mean()
        assert d == pytest.approx(float(expected), rel=1e-3, abs=1e-4)
    assert r.init == 'multi'                      # the model's own settings are left alone
    with pytest.raises(ValueError, match='positive'):
        paper_retargeter(r, train, candidates=(0.0,))


def test_choose_lr_keeps_the_rate_whose_sent_commands_are_closest_by_d(setup):
    from face_retarget.method.solver.tuning import choose_lr

    r, split = setup
    r = replace(r, init='rest', projection='step', skin_refine=0.5, steps=60)
    val = split.y[split.val]
    choice = choose_lr(r, val, candidates=(0.001, 0.05, 0.5), limit=16)
    assert [lr for lr, _ in choice.rows] == [0.001, 0.05, 0.5]
    assert choice.lr == min(choice.rows, key=lambda row: row[1])[0]
    assert choice.tuning_targets == 16
    # d of what would be sent: rounded commands with the skin rule kept, not the raw solution
    pick = np.unique(np.linspace(0, val.shape[0] - 1, 16).round().astype(np.int64))
    for lr, d in choice.rows:
        sent = replace(r, lr=lr).solve(val[pick])
        assert not r.robot.violations(sent).any()
        expected = surrogate_distance(r.surrogate, r.robot.normalise(sent), val[pick],
                                      r.robot.blendshape_mask).mean()
        assert d == pytest.approx(float(expected), rel=1e-5, abs=1e-6)
    # a rate far too small for 60 steps barely leaves the start: it cannot be the choice
    assert choice.lr != 0.001
    assert choice.as_metadata()['lr'] == choice.lr
    with pytest.raises(ValueError, match='need tuning targets'):
        choose_lr(r, np.zeros((0, 52)))
