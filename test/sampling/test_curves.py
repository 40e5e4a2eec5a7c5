"""The learning-curve study at toy sizes: every model on the same targets, prefixes, report."""

import json

import numpy as np
import pytest
from support.takes import write_take

from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.model import load_model
from face_retarget.method.training import TrainConfig
from face_retarget.sampling.active import ActiveSettings
from face_retarget.sampling.curves import CurveSpec, run_curves
from face_retarget.sampling.curves_report import curves_json, curves_markdown, plot_curves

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


def test_models_are_trained_on_prefixes_and_baselines_on_the_largest_random(study):
    tmp, result = study
    bundle = load_model(tmp / 'out' / 'model_random_60.pt', robot=ROBOT)
    assert bundle.metadata['training']['split_sizes'][0] == 48     # 8/10 of the first 60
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
    assert all(p.surrogate == 'paper' for p in result.points)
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
