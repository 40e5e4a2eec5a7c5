"""Closed-loop evaluation: method registry, measurement, human targets, the CLI end to end."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from face_retarget.cli import main
from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.dataset import load_collections
from face_retarget.data.livelink import Recording, read_livelink_csv
from face_retarget.evaluation.closed_loop import evaluate_methods, human_targets, measure, model_split
from face_retarget.evaluation.methods import DEFAULT_METHODS, METHODS, build_methods, register_method
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.live.calibration import CalibrationError
from face_retarget.method.model import load_model
from face_retarget.method.solver.retargeter import load_retargeter

REPO = Path(__file__).resolve().parents[2]
HUMAN = Path('data/human-arkit/alex_rom_3.csv')   # in the shared data
BAG = REPO / 'bags' / 'nikola_sim_300'


@pytest.fixture(scope='module')
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp('model') / 'model.pt'
    rc = main(['train', str(BAG), '--out', str(path), '--grid', 'tiny', '--inverse-grid', 'tiny',
               '--max-epochs', '20', '--quiet', '--threads', '1'])
    assert rc == 0
    return path


@pytest.fixture(scope='module')
def split(model):
    r = load_retargeter(model)
    return r, model_split(r, load_collections([BAG]))


def test_registry_adds_and_refuses_methods(split):
    _r, s = split
    assert set(DEFAULT_METHODS) <= set(METHODS)
    register_method('rest_pose', lambda ctx: lambda t: np.repeat(ctx.robot.rest[None], len(t), 0))
    try:
        methods = build_methods(s.context, ['rest_pose', 'nearest_neighbour'])
        assert list(methods) == ['rest_pose', 'nearest_neighbour']
        with pytest.raises(ValueError, match='already registered'):
            register_method('rest_pose', lambda ctx: None)
    finally:
        del METHODS['rest_pose']
    with pytest.raises(ValueError, match='reserved'):
        register_method('oracle', lambda ctx: None)
    with pytest.raises(ValueError, match='unknown method'):
        build_methods(s.context, ['telepathy'])


def test_closed_loop_metrics_rank_oracle_far_below_random(split):
    r, s = split
    face = make_virtual_face(load_robot(), seed=4)   # the virtual Nikola (config/nikola_sim.yaml)
    result = evaluate_methods(build_methods(s.context, ['random', 'nearest_neighbour']),
                              s.test_targets, face, r.robot, r.robot_default, s.weights,
                              oracle_commands=s.test_commands, label='t')
    assert list(result.methods) == ['random', 'nearest_neighbour', 'oracle']
    oracle, rand = result.methods['oracle'], result.methods['random']
    assert oracle.bd.mean < 0.3 * rand.bd.mean
    assert oracle.bd.mean + oracle.bd.ci < rand.bd.mean - rand.bd.ci
    assert result.best('bd') != 'oracle'          # the oracle is a reference, not a contender
    assert oracle.per_blendshape.shape == (52,)
    data = result.to_json()
    assert data['ci_method'] == 'normal' and 'independent targets' in data['interval']
    json_row = data['methods']['random']
    assert set(json_row) == {'bd', 'bd_ci', 'wbd', 'wbd_ci', 'ms_per_target', 'bd_per_target',
                             'wbd_per_target'}
    # anyone can recompute the interval from the per-target values
    assert len(json_row['bd_per_target']) == s.test_targets.shape[0]
    values = np.array(json_row['bd_per_target'])
    assert values.mean() == pytest.approx(json_row['bd'], abs=1e-5)
    assert 1.96 * values.std(ddof=1) / np.sqrt(values.size) == pytest.approx(json_row['bd_ci'],
                                                                              abs=1e-5)


def test_unsafe_commands_are_refused(split):
    r, s = split
    face = make_virtual_face(load_robot(), seed=4)
    i, j = r.robot.antagonistic_pairs[0]
    bad = np.zeros((3, r.robot.num_actuators))
    bad[:, i] = bad[:, j] = 100
    with pytest.raises(ValueError, match='skin pair'):
        measure(bad, np.zeros((3, 52)), face, r.robot, r.robot_default, s.weights, name='bad')
    with pytest.raises(ValueError, match='shape'):
        measure(bad[:2], np.zeros((3, 52)), face, r.robot, r.robot_default, s.weights)


def test_model_split_refuses_another_bag(split, tmp_path):
    r, s = split
    assert s.test_targets.shape == (30, 52) and s.context.train_commands.shape[0] == 240
    data = load_collections([BAG])
    data.commands, data.observed = data.commands[:200], data.observed[:200]
    with pytest.raises(ValueError, match='not the bag it was trained on'):
        model_split(r, data)


@pytest.mark.data
def test_human_targets_calibrate_on_the_first_second_and_subsample(shared):
    recording = read_livelink_csv(shared / HUMAN)
    targets = human_targets(recording, samples=50)
    assert targets.shape == (50, 52)
    assert targets.min() >= 0.0 and targets.max() <= 1.0
    assert targets.max() > 0.3                    # a range-of-motion take moves a lot
    moving = Recording(np.arange(100) / 60.0, np.random.default_rng(0).random((100, 52)), 'x')
    with pytest.raises(CalibrationError, match='moved during calibration'):
        human_targets(moving)


@pytest.mark.data
def test_evaluate_cli_writes_the_json_the_issue_specifies(model, tmp_path, shared):
    out = tmp_path / 'eval.json'
    rc = main(['evaluate', '--model', str(model), '--json', str(out), '--quiet', '--threads', '1',
               '--plots', str(tmp_path / 'plots'), '--markdown', str(tmp_path / 'e.md')])
    assert rc == 0
    methods = json.loads(out.read_text())['methods']
    assert set(methods) == set(DEFAULT_METHODS) | {'oracle'}
    for row in methods.values():
        assert row['bd'] > 0 and row['bd_ci'] >= 0 and row['wbd'] > 0
    assert methods['oracle']['bd'] < 0.3 * methods['random']['bd']   # evaluated on the right face
    assert (tmp_path / 'plots' / 'methods_bd_wbd.png').stat().st_size > 1000
    assert 'Oracle' in (tmp_path / 'e.md').read_text()

    rc = main(['evaluate', '--model', str(model), '--human', str(shared / HUMAN), '--human-samples', '20',
               '--methods', 'linear_regression', 'surrogate_adam', '--json', str(out), '--quiet',
               '--threads', '1'])
    assert rc == 0
    data = json.loads(out.read_text())
    methods = data['methods']
    assert set(methods) == {'linear_regression', 'surrogate_adam'}   # no oracle for humans
    # a take's frames are correlated: block bootstrap over time, its times in the JSON
    (take,) = data['evaluations']
    assert take['ci_method'] == 'block_bootstrap' and take['block_seconds'] == 5.0
    assert len(take['target_times']) == 20 == len(take['methods']['surrogate_adam']['wbd_per_target'])
    assert 'block bootstrap (5 s blocks' in take['interval']


@pytest.mark.data
def test_evaluate_calibration_auto_tracks_the_neutral_and_refuses_a_take_without_one(
        model, tmp_path, shared, capsys):
    out = tmp_path / 'auto.json'
    assert main(['evaluate', '--model', str(model), '--human', str(shared / HUMAN),
                 '--human-samples', '20', '--methods', 'surrogate_adam', '--calibration', 'auto',
                 '--json', str(out), '--quiet']) == 0
    (take,) = json.loads(out.read_text())['evaluations']
    assert take['label'].endswith('calibration auto')
    assert 'neutral tracked on the fly' in take['notes']['calibration']
    # every frame shuffled: no still moment anywhere, so no neutral and no numbers
    header, *rows = (shared / HUMAN).read_text().splitlines()
    cells = np.array([r.split(',') for r in rows[:900]], dtype=object)
    rng = np.random.default_rng(0)
    cells[:, 2:] = cells[rng.permutation(len(cells)), 2:]
    for k in range(2, cells.shape[1]):
        cells[:, k] = cells[rng.permutation(len(cells)), k]
    moving = tmp_path / 'moving.csv'
    moving.write_text('\n'.join([header, *(','.join(r) for r in cells)]) + '\n')
    capsys.readouterr()
    assert main(['evaluate', '--model', str(model), '--human', str(moving), '--methods',
                 'surrogate_adam', '--calibration', 'auto', '--json', str(tmp_path / 'x.json'),
                 '--quiet']) == 2
    captured = capsys.readouterr()
    assert 'moving.csv: no neutral found by automatic calibration' in captured.err
    assert captured.err.strip().count('\n') == 0 and '|' not in captured.out
    assert not (tmp_path / 'x.json').exists()


def test_frames_not_retargeted_hold_the_rest_pose(split):
    r, s = split
    face = make_virtual_face(load_robot(), seed=4)
    methods = build_methods(s.context, ['nearest_neighbour'])
    targets = s.test_targets[:6]
    mask = np.array([True, False, True, False, False, True])
    partly = evaluate_methods(methods, targets, face, r.robot, r.robot_default, s.weights,
                              retargeted=mask, solve_targets=targets)
    rest = measure(np.repeat(r.robot.rest[None], 6, 0), targets, face, r.robot, r.robot_default,
                   s.weights)
    solved = evaluate_methods(methods, targets, face, r.robot, r.robot_default, s.weights)
    bd = partly.methods['nearest_neighbour'].bd_per_target
    np.testing.assert_allclose(bd[~mask], rest.bd_per_target[~mask], rtol=0.02)
    np.testing.assert_allclose(bd[mask], solved.methods["nearest_neighbour"].bd_per_target[mask],
                               rtol=0.02)
    with pytest.raises(ValueError, match='retargeted mask'):
        evaluate_methods(methods, targets, face, r.robot, r.robot_default, s.weights,
                         retargeted=mask[:3])


@pytest.mark.data
def test_a_take_shorter_than_two_blocks_is_refused_in_one_line(model, tmp_path, shared, capsys):
    lines = (shared / HUMAN).read_text().splitlines()
    short = tmp_path / 'short.csv'
    short.write_text('\n'.join(lines[:30 * 8]) + '\n')     # 8 s at 30 fps: 7 s after calibration
    assert main(['evaluate', '--model', str(model), '--human', str(short), '--human-samples', '20',
                 '--methods', 'linear_regression', '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0
    assert 'short.csv spans' in err and 'shorter than 2 bootstrap blocks of 5 s' in err
    assert main(['evaluate', '--model', str(model), '--human', str(short), '--human-samples', '20',
                 '--methods', 'linear_regression', '--quiet', '--block-seconds', '0.5']) == 2
    assert '--block-seconds must be at least 1' in capsys.readouterr().err
    # with 2 s blocks the same take has an interval
    assert main(['evaluate', '--model', str(model), '--human', str(short), '--human-samples', '20',
                 '--methods', 'linear_regression', '--quiet', '--block-seconds', '2']) == 0


def test_evaluate_cli_user_errors_are_one_line(model, tmp_path, capsys):
    assert main(['evaluate', '--model', str(tmp_path / 'nope.pt')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'no such model file' in err
    assert main(['evaluate', '--model', str(model), '--methods', 'telepathy']) == 2
    assert "unknown method 'telepathy'" in capsys.readouterr().err
    assert main(['evaluate', '--model', str(model), '--data', str(tmp_path / 'nobag')]) == 2
    assert 'not found' in capsys.readouterr().err


@pytest.mark.data  # the demo's human takes: the shared data by default
def test_demo_writes_a_generated_report_with_plots(tmp_path, shared, capsys):
    report = tmp_path / 'EVALUATION.md'
    rc = main(['demo', '--out', str(tmp_path / 'run'), '--samples', '200', '--grid', 'tiny',
               '--inverse-grid', 'tiny', '--max-epochs', '3', '--human-samples', '8',
               '--solver-samples', '8', '--steps-list', '0', '5', '--report', str(report),
               '--plots', str(tmp_path / 'plots'), '--quiet', '--threads', '1',
               '--amortized-steps', '20', '--split-seed', '3', '--hard-face-samples', '200',
               '--curve-sizes', '0', '--settle-seeds', '2'])
    assert rc == 0
    # the solver studies run once, on the demo's model, not again for each settle-study model
    out = capsys.readouterr().out
    for study in ('Solver comparison', 'Steps sweep', 'Learning-rate sweep'):
        assert out.count(study) == 1, study
    # the amortized network trains on the surrogate's own split (seed 3), not on its test targets
    bundle = load_model(tmp_path / 'run' / 'model.pt')
    assert bundle.metadata['amortized']['split_seed'] == bundle.metadata['training']['split_seed'] == 3
    # the settle study: two initial-weights seeds per kind of reading, on the same split
    study = json.loads((tmp_path / 'run' / 'evaluation.json').read_text())['settle_study']
    assert study['init_seeds'] == [3, 4] and all(len(r['per_seed']) == 2 for r in study['rows'])
    # judged on a reference default apart from both collections; the settled one's beside it
    assert study['reference_reads'] == 600 and study['reference_gap_l1'] > 0
    assert [r['targets'] for r in study['rows_settled_default']] == [
        r['targets'] for r in study['rows']]
    assert all(a['bd_settled'] != b['bd_settled']
               for a, b in zip(study['rows'], study['rows_settled_default']))
    second = load_model(tmp_path / 'run' / 'model_settled_init4.pt').metadata['training']
    assert (second['init_seed'], second['split_seed']) == (4, 3)
    # settle predict: the same commands read sooner, its models against the same settled ones
    predicted = study['predict']
    assert 0 < predicted['robot_seconds'] < study['robot_seconds']
    assert [r['targets'] for r in predicted['rows']] == [r['targets'] for r in study['rows']]
    assert all(r['bd_settled'] == s['bd_settled'] and r['bd_predict'] > 0
               for r, s in zip(predicted['rows'], study['rows']))
    assert bag_custom_data(tmp_path / 'run' / 'collection_predict')['settle'] == 'predict'
    np.testing.assert_array_equal(load_collections([tmp_path / 'run' / 'collection_predict']).commands,
                                  load_collections([tmp_path / 'run' / 'collection']).commands)
    text = report.read_text()
    assert 'Amortized (one network pass)' in text and 'Amortized + 10 Adam steps' in text
    # the paper's own recipe beside the default in every table, its learning rate stated
    assert text.count("| The paper's recipe (rest, 200 steps, clip at end) |") == 4   # + hard face
    assert 'lowest mean surrogate distance d on' in text and "the paper's recipe BD" in text
    # the model's own rate was chosen by train (auto) on validation targets, and says so
    lr = bundle.metadata['training']['solver_lr_choice']['lr']
    assert bundle.metadata['solver']['lr'] == lr
    assert f"The model's rate {lr:g} was chosen by `train`" in text
    assert 'do not edit by hand' in text and '**cpu**' in text and '**command**' in text
    for heading in ('held-out test split', 'alex_rom_3.csv', 'alex_rom_4.csv',
                    'Solver start and projection', 'Fig. 4', 'Acceptance checks', 'Faces (Fig. 5)',
                    'largest sum of calibrated target',
                    'Automatic calibration against the button', '| alex_rom_4.csv | surrogate_adam |',
                    '| dao.gesichter | | 180 | not measured: the button refuses',
                    '| baseline BD / our BD | paper Table I (robot) | paper Table II (human) | '
                    'default face, robot | alex_rom_3.csv | alex_rom_4.csv | hard face, robot |',
                    '| inverse_nn | 2.11 | 1.42 |', '**The hard face**', 'redundant pairs',
                    'Inverse network ', 'Solver learning rate', 'stopped by',
                    # both studies judge their ratio on the same targets, paired
                    '| auto / settled [paired 95% interval] | training noise: settled seed 4 / '
                    'seed 3 |', '| auto / button [paired 95% interval] |',
                    'Each seed on its own', 'judged on the 2-seed mean',
                    'worst BD ratio ', 'Ratio intervals: paired percentile bootstrap',
                    'a reference robot default, the mean of 600 settled reads at rest',
                    '**Beyond the paper: `--settle predict`** (opt-in).',
                    '| predict / settled [paired 95% interval] |', 'The same goal for predict: **',
                    "| auto / settled, reference default | auto / settled, settled collection's "
                    'default |',
                    'Learning curves: samples, robot hours, random and active collection\n\n'
                    'Not run (--curve-sizes 0).'):
        assert heading in text
    for name in ('methods_bd_wbd', 'per_blendshape_robot', 'per_blendshape_alex_rom_4', 'steps_fig4',
                 'faces_alex_rom_3', 'faces_alex_rom_4'):
        png = tmp_path / 'plots' / f'{name}.png'
        assert png.read_bytes()[:4] == b'\x89PNG'
        assert f'({Path("plots") / png.name})' in text


def test_targets_of_another_collection_score_every_model_on_the_same_targets(model, tmp_path):
    """`evaluate --targets BAG`: BAG's held-out split, whatever the model was trained on."""
    from face_retarget.data.collection import collect
    from face_retarget.evaluation.closed_loop import targets_split

    robot = load_robot()
    other = tmp_path / 'other'
    collect(make_virtual_face(robot, seed=2), robot, other, 90, seed=11)
    r = load_retargeter(model)
    own = model_split(r, load_collections([BAG]))
    theirs = targets_split(r, load_collections([BAG]), load_collections([other]))
    other_data = load_collections([other])
    assert theirs.test_targets.shape == (9, 52) and theirs.source == str(other)
    np.testing.assert_array_equal(theirs.robot_default, other_data.robot_default)
    assert not np.array_equal(theirs.test_targets, own.test_targets[:9])
    # the baselines still learn from the model's own training split
    np.testing.assert_array_equal(theirs.context.train_commands, own.context.train_commands)
    # or calibrated with a default measured apart from both collections
    reference = other_data.robot_default + 0.02
    apart = targets_split(r, load_collections([BAG]), other_data, robot_default=reference)
    np.testing.assert_array_equal(apart.robot_default, reference)
    np.testing.assert_allclose(apart.test_targets,
                               np.clip(theirs.test_targets + other_data.robot_default - reference,
                                       0, 1), atol=1e-12)
    for bad, why in ((reference[:51], r'shape \(52,\)'), (np.full(52, np.nan), 'NaN')):
        with pytest.raises(ValueError, match=why):
            targets_split(r, load_collections([BAG]), other_data, robot_default=bad)
    runs = []
    for _ in range(2):
        out = tmp_path / f'eval{len(runs)}.json'
        rc = main(['evaluate', '--model', str(model), '--targets', str(other), '--methods',
                   'nearest_neighbour', '--json', str(out), '--quiet'])
        assert rc == 0
        runs.append(json.loads(out.read_text()))
    # the same targets every time: the oracle (BAG's own commands) scores alike on one face seed
    assert runs[0]['methods']['oracle'] == runs[1]['methods']['oracle']
    assert 'held-out test split of other' in runs[0]['evaluations'][0]['label']


def test_a_model_without_a_test_split_is_scored_only_on_another_collection(tmp_path, capsys):
    """A learning-curve model trains on 9/10 of its samples and validates on the rest: its
    own bag has no test targets left, so `evaluate` asks for --targets and says why."""
    from face_retarget.data.collection import collect
    from face_retarget.data.dataset import NO_TEST_SPLIT
    from face_retarget.evaluation.closed_loop import targets_split
    from face_retarget.method.model import save_model
    from face_retarget.method.training import TrainConfig, fit_model

    data = load_collections([BAG])
    path = tmp_path / 'all_samples.pt'
    save_model(path, fit_model(data, (TrainConfig(hidden=16, depth=1, max_epochs=3),),
                               split_ratios=NO_TEST_SPLIT))
    r = load_retargeter(path)
    own = model_split(r, data)
    assert own.test_targets.shape == (0, 52) and len(own.context.train_commands) == 270
    rc = main(['evaluate', '--model', str(path), '--methods', 'nearest_neighbour', '--quiet'])
    assert rc == 2 and 'trained with no test split' in capsys.readouterr().err
    other = tmp_path / 'other'
    collect(make_virtual_face(load_robot(), seed=2), load_robot(), other, 90, seed=11)
    assert targets_split(r, data, load_collections([other])).test_targets.shape == (9, 52)


def test_lr_sweep_measures_each_rate_in_closed_loop_and_the_verdict_follows_the_intervals(split):
    from face_retarget.evaluation.report import lr_table, lr_verdict
    from face_retarget.evaluation.studies import lr_sweep

    r, s = split
    face = make_virtual_face(load_robot(), seed=4)
    rows = lr_sweep(replace(r, init='rest', steps=30), s.val_targets[:12], face, s.weights,
                    [1e-5, 0.05])
    assert [row['lr'] for row in rows] == [1e-5, 0.05]
    # a rate that barely moves from rest leaves the surrogate distance far higher
    assert rows[0]['surrogate_distance'] > 1.1 * rows[1]['surrogate_distance']
    assert '| 0.05 (default, lowest BD) |' in lr_table(rows, 0.05)
    made = [{'lr': 0.01, 'bd': 1.0, 'bd_ci': 0.05}, {'lr': 0.05, 'bd': 1.03, 'bd_ci': 0.05},
            {'lr': 0.2, 'bd': 1.2, 'bd_ci': 0.05}]
    assert 'the default stands' in lr_verdict(made, 0.05)
    assert 'train with --solver-lr 0.01, or with the default --solver-lr auto' in lr_verdict(made, 0.2)
    # A rate `train` chose by d: the verdict says how, and whether the face bears it out.
    choice = {'lr': 0.05, 'tuning_targets': 40,
              'rows': [{'lr': 0.01, 'surrogate_distance': 0.004},
                       {'lr': 0.05, 'surrogate_distance': 0.003}]}
    held = lr_verdict(made, 0.05, choice)
    assert held.startswith("The model's rate 0.05 was chosen by `train`")
    assert '40 validation targets (0.01: 0.0040, 0.05: 0.0030)' in held
    assert held.endswith('the face confirms the choice.')
    missed = lr_verdict(made, 0.2, {**choice, 'lr': 0.2})
    assert 'd chose a rate the face does not bear out (`train --solver-lr 0.01`' in missed


def test_linked_reports_name_each_reports_robot_date_and_commit(tmp_path):
    from face_retarget.evaluation.report import linked_reports

    folder = tmp_path / 'evaluation' / 'unseen'
    assert linked_reports(folder, tmp_path, 'make unseen') == ''
    folder.mkdir(parents=True)
    (folder / 'other20.md').write_text('# Evaluation\n\n- **date**: 2026-12-13 20:20 UTC\n'
                                       '- **commit**: abc1234\n- **robot**: other20 (20 actuators)\n')
    text = linked_reports(folder, tmp_path, 'make unseen')
    assert '`make unseen`' in text
    assert ('- [other20](evaluation/unseen/other20.md): other20 (20 actuators) (generated '
            '2026-12-13 20:20 UTC, commit abc1234)') in text


@pytest.mark.data
def test_evaluate_reads_a_live_link_packet_capture_as_a_take(model, tmp_path, shared, capsys):
    import gzip
    import struct

    from face_retarget.data.livelink import encode_livelink_packet, read_livelink_csv

    # the first 20 s of the CSV take as the UDP packets Live Link Face sends, in a capture
    rec = read_livelink_csv(shared / HUMAN)
    keep = rec.times < 20.0
    packets = [encode_livelink_packet(b, frame=round(60 * t))
               for t, b in zip(rec.times[keep], rec.blendshapes[keep])]
    blob = b''.join(struct.pack('>I', len(p)) + p for p in packets)
    capture = tmp_path / 'take.gesichter'
    capture.write_bytes(gzip.compress(struct.pack('>BI', 6, len(packets)) + blob))
    out = tmp_path / 'capture.json'
    assert main(['evaluate', '--model', str(model), '--human', str(capture), '--human-samples',
                 '20', '--methods', 'linear_regression', '--json', str(out), '--quiet']) == 0
    (take,) = json.loads(out.read_text())['evaluations']
    assert take['label'].startswith('Human take take.gesichter')
    assert len(take['target_times']) == 20
    # the shared capture has no still moment: neither calibration has a neutral, each says so
    capsys.readouterr()
    dao = shared / 'data' / 'livelink' / 'dao.gesichter'
    for calibration, says in (('auto', 'dao.gesichter: no neutral found by automatic calibration'),
                              ('button', 'dao.gesichter: the button (the neutral of its first '
                                         'second) refuses this take: face moved')):
        assert main(['evaluate', '--model', str(model), '--human', str(dao), '--methods',
                     'linear_regression', '--calibration', calibration, '--quiet']) == 2
        err = capsys.readouterr().err.strip()
        assert says in err and err.count('\n') == 0
