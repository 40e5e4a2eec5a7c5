"""Distillation (method.distillation): the additive teacher, its pseudo-samples, fit_model(distil)."""

import itertools
import pickle

import numpy as np
import pytest
import torch

from face_retarget.data.collection import read_robot_default
from face_retarget.data.dataset import CollectionData
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.distillation import (
    DEFAULT_TEACHERS,
    AdditiveTeacher,
    TeacherBuilder,
    TeacherEnsemble,
    bumps,
    pseudo_samples,
    student_seed,
    teacher_seed,
)
from face_retarget.method.model import SurrogateMLP, load_model, save_model
from face_retarget.method.training import SplitData, TrainConfig, fit_model, teach

FAST = TrainConfig(hidden=32, depth=2, lr=3e-3, batch=64, max_epochs=40)
# Trained until early stopping: a teacher cut short teaches nothing (about 1 s and 8 s here).
CONVERGED = TrainConfig(hidden=32, depth=2, lr=3e-3, batch=64, max_epochs=600,
                        plateau_patience=20, early_stop_patience=30)


def collection(n, seed=0):
    robot = load_robot()
    face = make_virtual_face(robot, seed=seed)
    commands = robot.sample_commands(np.random.default_rng(seed), n)
    return CollectionData(commands, face.observe(commands), read_robot_default(face, robot), robot,
                          ('memory',), seed)


def test_bumps_peak_at_their_centres_one_spacing_wide():
    x = torch.tensor([[-1.0, 0.0, 1.0]])
    phi = bumps(x, 5).reshape(3, 5)             # actuator after actuator
    np.testing.assert_allclose(phi[0, 0], 1.0)
    np.testing.assert_allclose(phi[1, 2], 1.0)
    np.testing.assert_allclose(phi[2, 4], 1.0)
    np.testing.assert_allclose(phi[1, 1], np.exp(-1.0), rtol=1e-6)   # one spacing away
    assert phi.shape == (3, 5) and bumps(torch.zeros(7, 4), 8).shape == (7, 32)
    with pytest.raises(ValueError, match='at least 2 bumps'):
        bumps(x, 1)


def test_teacher_predicts_in_the_unit_interval_and_its_additive_part_moves_it():
    torch.manual_seed(0)
    teacher = AdditiveTeacher(4, 52, FAST, bump_count=6).eval()
    x = torch.rand(64, 4) * 2 - 1
    with torch.no_grad():
        before = teacher(x)
        teacher.additive.weight.mul_(40.0)
        after = teacher(x)
        leaky = teacher.train()(x)     # training: a 1% slope beyond [0, 1], so no shape is stuck
    assert before.shape == (64, 52) and after.min() >= 0 and after.max() <= 1
    assert (after - before).abs().max() > 0.1
    assert leaky.min() < 0 and leaky.max() > 1
    inside = (after > 0) & (after < 1)
    torch.testing.assert_close(leaky[inside], after[inside])


def test_pseudo_samples_obey_the_skin_rule_and_ranges_and_follow_the_seed():
    robot = load_robot()
    torch.manual_seed(0)
    teacher = AdditiveTeacher(robot.num_actuators, 52, FAST)
    x, y = pseudo_samples(teacher, robot, 300, seed=4)
    assert x.shape == (300, robot.num_actuators) and y.shape == (300, 52)
    assert x.min() >= -1.0 and x.max() <= 1.0 and y.min() >= 0.0 and y.max() <= 1.0
    assert not robot.violations(np.rint(robot.denormalise(x))).any()     # never both sides of a pair
    again, _ = pseudo_samples(teacher, robot, 300, seed=4)
    other, _ = pseudo_samples(teacher, robot, 300, seed=5)
    np.testing.assert_array_equal(again, x)
    assert not np.allclose(other, x)
    with pytest.raises(ValueError, match='>= 0'):
        pseudo_samples(teacher, robot, -1, seed=0)


def test_a_distilled_surrogate_fits_few_samples_better_and_is_a_plain_model_file(tmp_path):
    """300 real samples: the teacher's 3000 pseudo-samples lower the *real* validation loss
    (by 23-31% over three faces and seeds; both trained until early stopping)."""
    data = collection(300)
    plain = fit_model(data, [CONVERGED])
    distilled = fit_model(data, [CONVERGED], distil=3000, distil_rounds=0, teachers=4)
    val = lambda b: b.metadata['training']['best']['val_loss']   # noqa: E731
    assert val(distilled) < 0.9 * val(plain)
    record = distilled.metadata['training']['distillation']
    assert record['pseudo_samples'] == 3000 and record['teacher']['config']['hidden'] == 32
    assert record['kept'] == 'distilled' and record['plain_val_loss'] == pytest.approx(val(plain))
    assert record['student_val_loss'] == val(distilled)
    assert record['rounds'] == 0 and record['round_val_losses'] == [] and record['rounds_kept'] == 0
    assert 'distillation' not in plain.metadata['training']
    # the split and the nearest-neighbour set are the real samples alone
    assert distilled.metadata['training']['split_sizes'] == plain.metadata['training']['split_sizes']
    assert distilled.extra_state['train_set']['x'].shape[0] == 240
    save_model(tmp_path / 'm.pt', distilled)
    loaded = load_model(tmp_path / 'm.pt')
    assert type(loaded.surrogate) is SurrogateMLP
    assert loaded.metadata['training']['distillation']['pseudo_samples'] == 3000


def test_born_again_rounds_are_kept_only_while_the_real_validation_loss_falls():
    """Each round's student learns the kept student's labels of the same commands, from its
    own seed; the model holds the last student whose real validation loss fell."""
    data = collection(300)
    first = fit_model(data, [CONVERGED], distil=3000, distil_rounds=0, teachers=4)
    rounds = fit_model(data, [CONVERGED], distil=3000, distil_rounds=3, teachers=4)
    record = rounds.metadata['training']['distillation']
    # the same teachers and first student, then the rounds
    assert record['student_val_loss'] == first.metadata['training']['best']['val_loss']
    assert record['rounds'] == 3 and record['rounds_seconds'] > 0
    losses = [record['student_val_loss'], *record['round_val_losses']]
    kept = record['rounds_kept']
    assert 1 <= len(record['round_val_losses']) <= 3
    assert all(b < a for a, b in itertools.pairwise(losses[:kept + 1]))    # each kept one fell
    if len(record['round_val_losses']) > kept:      # stopped early: the next did not fall
        assert losses[kept + 1] >= losses[kept] and len(losses) == kept + 2
    assert rounds.metadata['training']['best']['val_loss'] == losses[kept]
    if kept:
        assert not torch.equal(rounds.surrogate.input.weight, first.surrogate.input.weight)
    assert student_seed(7, 0) == 7 and len({student_seed(7, r) for r in range(4)}) == 4
    with pytest.raises(ValueError, match='distil_rounds must be >= 0'):
        fit_model(data, [FAST], distil=50, distil_rounds=-1)


def test_teach_labels_with_teachers_trained_on_the_real_split():
    data = collection(200)
    split = SplitData.from_collection(data, seed=0)
    (x, y), record = teach(split, data.robot, FAST, 50, seed=1)
    assert x.shape == (50, data.robot.num_actuators) and y.shape == (50, 52)
    assert record.pseudo == 50 and record.teachers == DEFAULT_TEACHERS
    members = record.teacher['members']
    assert len(members) == DEFAULT_TEACHERS
    assert all(1 <= m['best_epoch'] <= FAST.max_epochs for m in members)
    with pytest.raises(ValueError, match='distil must be >= 0'):
        fit_model(data, [FAST], distil=-5)
    with pytest.raises(ValueError, match='at least one teacher'):
        fit_model(data, [FAST], distil=50, teachers=0)


def test_the_ensemble_labels_with_its_members_mean():
    torch.manual_seed(0)
    members = [AdditiveTeacher(4, 52, FAST, bump_count=4) for _ in range(3)]
    for m in members:
        with torch.no_grad():
            m.additive.weight.normal_()
    x = torch.rand(16, 4) * 2 - 1
    with torch.no_grad():
        mean = torch.stack([m.eval()(x) for m in members]).mean(dim=0)
        torch.testing.assert_close(TeacherEnsemble(members).eval()(x), mean)
    assert len({teacher_seed(5, k) for k in range(4)}) == 4 and teacher_seed(5, 0) == 5
    with pytest.raises(ValueError, match='at least one teacher'):
        TeacherEnsemble([])


def test_teachers_from_different_seeds_validate_better_together_than_alone():
    """300 real samples: the mean of four teachers validates below the best of them (by 18-24%
    over three faces and seeds, all trained until early stopping), and teacher 0 is the one
    teacher that `teachers=1` trains."""
    data = collection(300)
    split = SplitData.from_collection(data, seed=0)
    (_, together), four = teach(split, data.robot, CONVERGED, 100, seed=0, teachers=4)
    (_, alone), one = teach(split, data.robot, CONVERGED, 100, seed=0, teachers=1)
    best_member = min(m['val_loss'] for m in four.teacher['members'])
    assert four.teacher['val_loss'] < 0.9 * best_member
    same = lambda m: {k: v for k, v in m.items() if k != 'seconds'}   # noqa: E731
    assert same(one.teacher['members'][0]) == same(four.teacher['members'][0])
    assert one.teacher['val_loss'] == pytest.approx(one.teacher['members'][0]['val_loss'], rel=1e-5)
    assert not np.allclose(together, alone)


def test_teachers_in_worker_processes_label_as_one_after_another():
    """`workers=2`: the teachers train in two spawned processes (TeacherBuilder travels, the
    weights come back) and the labels are those of training them in turn."""
    data = collection(200)
    split = SplitData.from_collection(data, seed=0)
    (x_seq, y_seq), in_turn = teach(split, data.robot, FAST, 60, seed=3, teachers=2)
    (x_par, y_par), parallel = teach(split, data.robot, FAST, 60, seed=3, teachers=2, workers=2)
    np.testing.assert_array_equal(x_par, x_seq)
    np.testing.assert_allclose(y_par, y_seq, atol=1e-6)
    assert [m['val_loss'] for m in parallel.teacher['members']] == pytest.approx(
        [m['val_loss'] for m in in_turn.teacher['members']], rel=1e-5)
    builder = TeacherBuilder(4, 52, 6)
    assert pickle.loads(pickle.dumps(builder)) == builder and builder(FAST).bump_count == 6


def test_a_distilled_surrogate_that_validates_worse_is_not_kept(monkeypatch):
    """The gate: labels that teach nothing (all zero) lose to the plain surrogate, which is
    then the model, weight for weight; a teacher no better than it trains no student."""
    import face_retarget.method.training as training

    data = collection(200)
    plain = fit_model(data, [FAST])
    real_pseudo = training.pseudo_samples

    def zero_labels(teacher, robot, count, seed):
        x, y = real_pseudo(teacher, robot, count, seed)
        return x, np.zeros_like(y)

    monkeypatch.setattr(training, 'pseudo_samples', zero_labels)
    gated = fit_model(data, [FAST], distil=2000, teachers=4)
    record = gated.metadata['training']['distillation']
    assert record['kept'] == 'plain: the distilled surrogate validated no better'
    assert record['student_val_loss'] > record['plain_val_loss']
    for name, tensor in plain.surrogate.state_dict().items():
        torch.testing.assert_close(gated.surrogate.state_dict()[name], tensor)
    monkeypatch.undo()

    real_teach = training.teach

    def poor_teacher(*args, **kwargs):
        rows, record = real_teach(*args, **kwargs)
        record.teacher['val_loss'] = 1.0
        return rows, record

    monkeypatch.setattr(training, 'teach', poor_teacher)
    record = fit_model(data, [FAST], distil=2000, teachers=4).metadata['training']['distillation']
    assert record['kept'].startswith('plain: the teacher validated no better')
    assert record['student_val_loss'] is None
