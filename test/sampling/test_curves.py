"""The learning-curve study at toy sizes: every model on the same targets, prefixes, report."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
from support.takes import write_take

from face_retarget.data.dataset import PAPER_SPLIT, load_collection_bag
from face_retarget.evaluation.metrics import IntervalRule, MeanCI
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.model import load_model
from face_retarget.method.training import TrainConfig
from face_retarget.sampling.active import ActiveSettings
from face_retarget.sampling.curves import (
    FIRST_ROUND_OF_RANDOM,
    TRAINING_SEED_STRIDE,
    CurvePoint,
    CurveResult,
    CurveSpec,
    run_curves,
    samples_digest,
)
from face_retarget.sampling.curves_report import (
    curves_json,
    curves_markdown,
    curves_table,
    goal_lines,
    plot_curves,
)

ROBOT = load_robot()
TINY = (TrainConfig(hidden=16, depth=1, max_epochs=3),)


@pytest.fixture(scope='module')
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('curves')
    spec = CurveSpec(
        sizes=(60, 100), prior=write_take(tmp / 'prior.csv', seed=1),
        human=write_take(tmp / 'held_out.csv', seconds=12.0, seed=2), targets_samples=200,
        configs=TINY, baseline_configs=TINY, human_samples=40, block_seconds=2.0,
        solver={'init': 'mid', 'lr': 0.05, 'steps': 20, 'projection': 'step', 'skin_refine': 0.5},
        active=ActiveSettings(first_round=60, round_size=40, epochs=2, hidden=16, depth=1,
                              threads=1))
    result = run_curves(spec, ROBOT, lambda: make_virtual_face(ROBOT, seed=0),
                        make_virtual_face(ROBOT, seed=0), tmp / 'out')
    return tmp, result


def test_every_strategy_and_size_is_scored_on_the_same_targets(study):
    tmp, result = study
    assert sorted((p.strategy, p.samples) for p in result.points) == [
        ('active', 60), ('active', 100), ('random', 60), ('random', 100)]
    assert result.targets_label.startswith('20 held-out targets of a random collection of 200')
    for p in result.points:
        assert p.robot['bd'].mean > 0 and p.robot['bd'].ci > 0 and p.human['bd'].ci > 0
        # settled readings: no robot time measured, so 1 s + the settle time per sample
        assert not p.robot_time_measured
        assert p.robot_hours == pytest.approx(p.samples * (1 + ROBOT.settle_time) / 3600)
    # Active's first round is random's (the same samples); then it goes its own way.
    active, random = (load_collection_bag(tmp / 'out' / name) for name in ('active', 'random'))
    np.testing.assert_array_equal(active.commands[:60], random.commands[:60])
    assert not np.array_equal(active.commands[60:], random.commands[60:])
    assert result.point('active', 100).rounds_train_seconds > 0
    assert result.point('active', 60).rounds_train_seconds == 0


def test_points_inside_the_active_first_round_are_randoms_models(study):
    """The same samples, readings included, make the same models: active's first-round point
    is random's (not trained and scored again); past the first round it has its own."""
    tmp, result = study
    first, random = result.point('active', 60), result.point('random', 60)
    assert first.surrogate == FIRST_ROUND_OF_RANDOM and first.strategy == 'active'
    assert first.robot['bd'] == random.robot['bd'] and first.human['bd'] == random.human['bd']
    np.testing.assert_array_equal(first.bd_per_target['robot'], random.bd_per_target['robot'])
    assert not (tmp / 'out' / 'model_active_60.pt').exists()
    assert (tmp / 'out' / 'model_active_100.pt').exists()
    assert result.point('active', 100).surrogate != FIRST_ROUND_OF_RANDOM
    assert "its points up to 60 are random's models and scores" in curves_markdown(
        result, None, tmp)
    with pytest.raises(ValueError, match='sizes up to 50 never leave the active first round'):
        replace(result.spec, sizes=(40, 50)).check()


def test_a_model_file_of_other_samples_is_trained_again(study):
    """A model records a digest of its samples: a file left from another collection (here
    random's model under active's name) is not reused."""
    tmp, result = study
    out = tmp / 'stale'
    shutil.copytree(tmp / 'out', out)
    shutil.copy(out / 'model_random_100.pt', out / 'model_active_100.pt')
    lines: list[str] = []
    run_curves(result.spec, ROBOT, lambda: make_virtual_face(ROBOT, seed=0),
               make_virtual_face(ROBOT, seed=0), out, lines.append)
    retrained = [line for line in lines if 'model_active_100.pt was trained with other samples' in line]
    assert len(retrained) == 1 and f'{out / "active"} changed' in retrained[0]
    assert not any('model_random_100.pt was trained' in line for line in lines)   # reused
    active = load_collection_bag(out / 'active')
    assert load_model(out / 'model_active_100.pt', robot=ROBOT).metadata['training'][
        'samples_digest'] == samples_digest(
        replace(active, commands=active.commands[:100], observed=active.observed[:100]))


def test_a_model_file_of_another_split_is_trained_again(study):
    """A study asked for the paper's 8:1:1 split does not reuse models split 9:1:0."""
    tmp, result = study
    out = tmp / 'paper_split'
    shutil.copytree(tmp / 'out', out)
    lines: list[str] = []
    spec = replace(result.spec, split_ratios=PAPER_SPLIT, strategies=('random',), baselines=False)
    run_curves(spec, ROBOT, lambda: make_virtual_face(ROBOT, seed=0),
               make_virtual_face(ROBOT, seed=0), out, lines.append)
    assert sum('was trained with split 9:1:0, not 8:1:1: training it again' in line
               for line in lines) == 2
    assert load_model(out / 'model_random_60.pt', robot=ROBOT).metadata['training'][
        'split_sizes'] == [48, 6, 6]


def test_a_baselines_model_without_its_inverse_network_is_trained_again(study):
    """The largest random model carries the inverse-NN baseline: a file of it without one
    (trained by a study without baselines) is not reused, or that baseline would go missing."""
    from face_retarget.method.model import save_model

    tmp, result = study
    out = tmp / 'no_inverse'
    shutil.copytree(tmp / 'out', out)
    bundle = load_model(out / 'model_random_100.pt', robot=ROBOT)
    bundle.extra_state.pop('inverse_nn')
    save_model(out / 'model_random_100.pt', bundle)
    lines: list[str] = []
    again = run_curves(replace(result.spec, strategies=('random',)), ROBOT,
                       lambda: make_virtual_face(ROBOT, seed=0), make_virtual_face(ROBOT, seed=0),
                       out, lines.append)
    assert any('model_random_100.pt was trained with no inverse network for the baselines'
               in line for line in lines)
    assert 'inverse_nn' in again.baselines[0].methods


def test_a_saved_model_with_a_dead_output_from_before_the_refit_is_trained_again(study):
    """A file from before training refit dead outputs (no 'dead_outputs' record) that has one
    is not what training makes now; one without a dead output is reused as it is."""
    from face_retarget.method.model import save_model
    from face_retarget.method.saturation import dead_outputs

    tmp, result = study
    out = tmp / 'dead_output'
    shutil.copytree(tmp / 'out', out)
    for n, kill in ((60, True), (100, False)):
        bundle = load_model(out / f'model_random_{n}.pt', robot=ROBOT)
        bundle.metadata['training'].pop('dead_outputs')
        if kill:
            y = bundle.extra_state['train_set']['y'].numpy()
            j = int(ROBOT.blendshape_indices[np.argmax(y[:, ROBOT.blendshape_indices].mean(0))])
            with torch.no_grad():
                bundle.surrogate.output.weight[j] = 0.0
                bundle.surrogate.output.bias[j] = -10.0
        save_model(out / f'model_random_{n}.pt', bundle)
    lines: list[str] = []
    run_curves(replace(result.spec, strategies=('random',)), ROBOT,
               lambda: make_virtual_face(ROBOT, seed=0), make_virtual_face(ROBOT, seed=0), out,
               lines.append)
    assert [line for line in lines if 'was trained with' in line] == [
        'learning curves: model_random_60.pt was trained with a dead output, from before '
        'training refit dead outputs: training it again']
    again = load_model(out / 'model_random_60.pt', robot=ROBOT)
    train_set = again.extra_state['train_set']
    assert dead_outputs(again.surrogate, train_set['x'].numpy(), train_set['y'].numpy()) == []
    assert 'dead_outputs' in again.metadata['training']
    assert 'dead_outputs' not in load_model(out / 'model_random_100.pt',
                                            robot=ROBOT).metadata['training']   # reused


def test_models_are_trained_on_prefixes_and_baselines_on_the_largest_random(study):
    tmp, result = study
    bundle = load_model(tmp / 'out' / 'model_random_60.pt', robot=ROBOT)
    # scored on the targets' collection, a model keeps no test split of its own samples
    assert bundle.metadata['training']['split_sizes'] == [54, 6, 0]    # 9/10 of the first 60
    assert bundle.metadata['training']['split_ratios'] == [9.0, 1.0, 0.0]
    assert 'first 60 samples' in bundle.metadata['training']['prefix_of']
    assert [set(b.methods) for b in result.baselines] == [
        {'random', 'nearest_neighbour', 'linear_regression', 'inverse_nn', 'surrogate_adam'}] * 2


def test_the_report_states_the_goals_and_draws_one_plot(study):
    tmp, result = study
    plot = plot_curves(result, tmp / 'plots' / 'curves.png')
    text = curves_markdown(result, plot, tmp)
    assert plot.stat().st_size > 10_000
    assert '| active | 100 |' in text and '](plots/curves.png)' in text
    assert 'Beyond: active, 60 samples against every baseline trained on random-100' in text
    assert 'alex_rom_4.csv and the Live Link packets are never learnt from' in text
    data = json.loads(json.dumps(curves_json(result)))
    assert len(data['points']) == 4


def test_distilled_curves_retrain_the_saved_models_and_say_so(study):
    """A study asked for distillation does not reuse models trained without it."""
    import shutil
    from dataclasses import replace

    tmp, result = study
    out = tmp / 'distilled'
    shutil.copytree(tmp / 'out', out)
    lines: list[str] = []
    spec = replace(result.spec, distil_to=110, strategies=('random',), teachers=2, distil_rounds=1)
    again = run_curves(spec, ROBOT, lambda: make_virtual_face(ROBOT, seed=0),
                       make_virtual_face(ROBOT, seed=0), out, lines.append)
    assert any('trained with no pseudo-samples, not 50 pseudo-samples of 2 teacher(s) and 1 '
               'born-again round(s): training it again' in line for line in lines)
    assert any('model_random_100.pt was trained with no pseudo-samples, not 10 pseudo-samples'
               in line for line in lines)
    bundle = load_model(out / 'model_random_60.pt', robot=ROBOT)
    assert bundle.metadata['training']['distillation']['pseudo_samples'] == 50
    assert bundle.metadata['training']['distillation']['teachers'] == 2
    assert load_model(out / 'model_random_100.pt', robot=ROBOT).metadata['training'][
        'distillation']['pseudo_samples'] == 10
    assert 'of n < 110 samples also learns from 110 - n skin-safe' in curves_markdown(again, None, tmp)
    assert "the paper's training (no distillation" in curves_markdown(result, None, tmp)
    # the table says which surrogate each model holds, as its model file records it
    assert all(p.surrogate == 'paper' for p in result.points if p.strategy == 'random')
    for n in (60, 100):
        kept = load_model(out / f'model_random_{n}.pt', robot=ROBOT).metadata['training'][
            'distillation']['kept']
        rounds = load_model(out / f'model_random_{n}.pt', robot=ROBOT).metadata['training'][
            'distillation']['rounds_kept']
        assert again.point('random', n).surrogate == (
            ('distilled, 1 round' if rounds else 'distilled') if kept == 'distilled'
            else 'plain kept')
        assert f'| {again.point("random", n).surrogate} |' in curves_markdown(again, None, tmp)
    assert 'labelled by the mean of 2 additive teachers' in curves_markdown(again, None, tmp)
    # ... nor models taught by another number of teachers
    lines.clear()
    run_curves(replace(spec, teachers=1), ROBOT,
               lambda: make_virtual_face(ROBOT, seed=0), make_virtual_face(ROBOT, seed=0), out,
               lines.append)
    assert any('model_random_60.pt was trained with 50 pseudo-samples of 2 teacher(s) and 1 '
               'born-again round(s), not 50 pseudo-samples of 1 teacher(s) and 1 born-again '
               'round(s)' in line for line in lines)
    assert load_model(out / 'model_random_60.pt', robot=ROBOT).metadata['training'][
        'distillation']['teachers'] == 1
    # ... nor models taught with another number of born-again rounds
    lines.clear()
    run_curves(replace(spec, teachers=1, distil_rounds=0), ROBOT,
               lambda: make_virtual_face(ROBOT, seed=0), make_virtual_face(ROBOT, seed=0), out,
               lines.append)
    assert any('model_random_60.pt was trained with 50 pseudo-samples of 1 teacher(s) and 1 '
               'born-again round(s), not 50 pseudo-samples of 1 teacher(s) and 0 born-again '
               'round(s)' in line for line in lines)
    record = load_model(out / 'model_random_60.pt', robot=ROBOT).metadata['training'][
        'distillation']
    assert record['rounds'] == 0 and record['round_val_losses'] == []
    with pytest.raises(ValueError, match='distil_to must be >= 0'):
        replace(spec, distil_to=-1).check()
    with pytest.raises(ValueError, match='teachers must be at least 1'):
        replace(spec, teachers=0).check()
    with pytest.raises(ValueError, match='workers must be at least 1'):
        replace(spec, workers=0).check()
    with pytest.raises(ValueError, match='distil_rounds must be >= 0'):
        replace(spec, distil_rounds=-1).check()


def test_a_point_of_several_training_seeds_is_their_mean_on_the_same_targets(study):
    """Seed 0's models are read again (their files keep their names); the next seed's are
    trained from a seed of their own and averaged with them, target by target."""
    import shutil
    from dataclasses import replace

    tmp, result = study
    out = tmp / 'seeds'
    shutil.copytree(tmp / 'out', out)
    second = TRAINING_SEED_STRIDE
    # a file under the second seed's name holding a model of another seed is not reused
    shutil.copy(out / 'model_random_60.pt', out / f'model_random_60_seed{second}.pt')
    lines: list[str] = []
    spec = replace(result.spec, strategies=('random',), training_seeds=2)
    assert spec.seeds() == [0, second]
    again = run_curves(spec, ROBOT, lambda: make_virtual_face(ROBOT, seed=0),
                       make_virtual_face(ROBOT, seed=0), out, lines.append)
    assert not any('(training seed 0)' in line for line in lines)       # seed 0: reused
    assert any(f'model_random_60_seed{second}.pt was trained with training seed 0, not '
               f'{second}: training it again' in line for line in lines)
    for n in (60, 100):
        bundle = load_model(out / f'model_random_{n}_seed{second}.pt', robot=ROBOT)
        assert bundle.metadata['training']['split_seed'] == second
        point, single = again.point('random', n), result.point('random', n)
        assert point.seeds == (0, second)
        # seed 0's model scores as it did alone; the point is the mean of both models
        assert point.seed_bd['robot'][0] == pytest.approx(single.robot['bd'].mean)
        assert point.seed_bd['human'][0] == pytest.approx(single.human['bd'].mean)
        assert point.seed_bd['robot'][1] != point.seed_bd['robot'][0]
        for which in ('robot', 'human'):
            assert getattr(point, which)['bd'].mean == pytest.approx(
                np.mean(point.seed_bd[which]))
            assert point.bd_per_target[which].shape == single.bd_per_target[which].shape
    table = curves_table(again)
    assert 'robot BD per seed | human BD per seed |' in table
    p = again.point('random', 100)
    assert f'| {p.seed_bd["robot"][0]:.3f}, {p.seed_bd["robot"][1]:.3f} |' in table
    assert '2 models per point, each with its own training seed (0, 1000' in curves_markdown(
        again, None, tmp)
    assert 'One model per point (training seed 0)' in curves_markdown(result, None, tmp)
    data = json.loads(json.dumps(curves_json(again)))
    assert data['points'][0]['training_seeds'] == [0, second]
    assert len(data['points'][0]['robot_bd_per_seed']) == 2
    with pytest.raises(ValueError, match='training_seeds must be at least 1'):
        replace(spec, training_seeds=0).check()


def _point(strategy: str, samples: int, robot_bd: np.ndarray, human_bd: np.ndarray) -> CurvePoint:
    rule = IntervalRule()
    return CurvePoint(strategy, samples, 0.0, False, 0.0, 0.0,
                      {'bd': rule.interval(robot_bd), 'wbd': MeanCI(0.0, 0.0, 1)},
                      {'bd': rule.interval(human_bd), 'wbd': MeanCI(0.0, 0.0, 1)},
                      seeds=(0, 1000), bd_per_target={'robot': robot_bd, 'human': human_bd})


def test_goals_are_judged_on_the_ratio_of_means_with_a_paired_interval_beside_it():
    rng = np.random.default_rng(0)
    ref_robot, ref_human = rng.uniform(0.3, 0.6, 400), rng.uniform(1.0, 2.0, 400)
    points = [
        _point('random', 20000, ref_robot, ref_human),
        # 5000: 4% worse on the robot targets, target by target (so a tight paired interval)
        _point('random', 5000, ref_robot * 1.04, ref_human * 0.98),
        # 2000: 20% worse on the robot targets
        _point('random', 2000, ref_robot * 1.2, ref_human),
    ]
    result = CurveResult(CurveSpec(strategies=('random',), baselines=False), points, [],
                         'observe', 'targets', 'take', {},
                         {'robot': IntervalRule(), 'human': IntervalRule()})
    lines, rows = goal_lines(result)
    five, two = rows
    assert five['robot_ratio'] == pytest.approx(1.04) and five['met']
    assert five['robot_ratio_interval']['low'] == pytest.approx(1.04)    # the same on every resample
    assert two['robot_ratio'] == pytest.approx(1.2) and not two['met']
    assert 'robot BD 0.' in lines[0] and '1.040 x [1.040, 1.040; the whole interval is at or ' \
        'below 1.05] (goal <= 1.05): **met**' in lines[0]
    assert 'the whole interval is above 1.15] (goal <= 1.15): **NOT met**' in lines[1]
    # points without targets' values (an older study's JSON, say): the ratio alone
    bare = CurveResult(result.spec, [CurvePoint(p.strategy, p.samples, 0.0, False, 0.0, 0.0,
                                                p.robot, p.human) for p in points],
                       [], 'observe', 'targets', 'take', {})
    bare_lines, bare_rows = goal_lines(bare)
    assert bare_rows[0]['robot_ratio_interval'] is None
    assert '= 1.040 x (goal <= 1.05)' in bare_lines[0]
