"""Active collection: rounds in the bag's metadata, safe commands, exact resume, bad input."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from support.takes import write_take

from face_retarget.data.bagio import BagError, bag_custom_data
from face_retarget.data.collection import collect, sample_commands_at
from face_retarget.data.dataset import load_collection_bag
from face_retarget.face.robot import load_robot
from face_retarget.face.sim import make_virtual_face
from face_retarget.method.training import SplitData
from face_retarget.sampling import ActiveSettings, PriorError, make_sampler
from face_retarget.sampling.active import STATE_FILE

ROBOT = load_robot()
# Tiny rounds and a tiny surrogate: these tests are about the rounds' plumbing, not accuracy.
# All three sources in every round: 16 random, 16 solved for the prior, 8 near the worst.
SETTINGS = ActiveSettings(first_round=60, round_size=40, epochs=3, hidden=16, depth=1, threads=1,
                          random_share=0.4, prior_share=0.4)
SAMPLES = 180


class SteadyFace:
    """The virtual face without camera noise, so that two runs read exactly the same faces;
    it can be made to fail after a number of reads, like a robot link dropping."""

    def __init__(self, fail_after=None):
        self.inner = make_virtual_face(ROBOT, seed=0)
        self.calls = 0
        self.fail_after = fail_after

    def observe(self, commands):
        self.calls += 1
        if self.fail_after is not None and self.calls > self.fail_after:
            raise ConnectionError('link to the robot lost')
        return self.inner.expected(commands)


def _active(take, samples=SAMPLES, settings=SETTINGS):
    return make_sampler('active', ROBOT, 3, samples, priors=[take], settings=settings)


def _collect(face, bag, take, resume=False):
    return collect(face, ROBOT, bag, SAMPLES, 3, checkpoint_every=25, resume=resume,
                   sampler=_active(take))


def test_active_rounds_are_safe_and_recorded(tmp_path):
    take = write_take(tmp_path / 'take.csv')
    bag = tmp_path / 'bag'
    result = _collect(SteadyFace(), bag, take)
    assert result.complete and result.samples == SAMPLES
    data = load_collection_bag(bag)
    assert not ROBOT.violations(data.commands).any()
    # Round 0 is the paper's random rule: the same draws as a random collection.
    np.testing.assert_array_equal(data.commands[:60], sample_commands_at(ROBOT, 3, 0, 60))
    # ... the later rounds are not.
    assert not np.array_equal(data.commands[60:], sample_commands_at(ROBOT, 3, 60, SAMPLES - 60))
    meta = bag_custom_data(bag)
    assert meta['strategy'] == 'active' and meta['strategy_prior'].startswith('take.csv (')
    assert json.loads(meta['strategy_settings'])['round_size'] == 40
    rounds = json.loads(meta['strategy_rounds'])
    assert [r['start'] for r in rounds] == [60, 100, 140]
    assert all(r['train_seconds'] >= 0 and r['random'] + r['prior'] + r['error'] == 40
               for r in rounds)
    assert (rounds[0]['random'], rounds[0]['prior'], rounds[0]['error']) == (16, 16, 8)


def test_without_a_prior_its_share_is_drawn_at_random(tmp_path):
    bag = tmp_path / 'bag'
    sampler = make_sampler('active', ROBOT, 3, 100, settings=SETTINGS)
    collect(SteadyFace(), ROBOT, bag, 100, 3, sampler=sampler)
    meta = bag_custom_data(bag)
    assert meta['strategy_prior'] == 'none'
    (only,) = json.loads(meta['strategy_rounds'])
    assert (only['random'], only['prior'], only['error']) == (32, 0, 8)


def test_interrupted_active_collection_resumes_exactly(tmp_path):
    take = write_take(tmp_path / 'take.csv')
    whole, cut = tmp_path / 'whole', tmp_path / 'cut'
    _collect(SteadyFace(), whole, take)
    # Reads: the robot default, then batches of 25, 25, 10 (round 0), 25 | the link drops.
    with pytest.raises(ConnectionError):
        _collect(SteadyFace(fail_after=5), cut, take)
    committed = int(bag_custom_data(cut)['samples_committed'])
    assert 60 < committed < 100          # inside round 1, whose plan is on disk
    result = _collect(SteadyFace(), cut, take, resume=True)
    assert result.new_samples == SAMPLES - committed
    # None drawn twice, none lost: the same commands as the uninterrupted run, in order.
    np.testing.assert_array_equal(load_collection_bag(cut).commands,
                                  load_collection_bag(whole).commands)


def test_resume_without_the_rounds_state_is_refused(tmp_path):
    take = write_take(tmp_path / 'take.csv')
    bag = tmp_path / 'bag'
    with pytest.raises(ConnectionError):
        _collect(SteadyFace(fail_after=5), bag, take)
    (bag / STATE_FILE).unlink()
    with pytest.raises(BagError, match='cannot be continued exactly'):
        _collect(SteadyFace(), bag, take, resume=True)


def test_resume_with_other_settings_or_strategy_is_refused(tmp_path):
    take = write_take(tmp_path / 'take.csv')
    bag = tmp_path / 'bag'
    with pytest.raises(ConnectionError):
        _collect(SteadyFace(fail_after=2), bag, take)
    other = ActiveSettings(first_round=60, round_size=50, epochs=3, hidden=16, depth=1)
    with pytest.raises(BagError, match='active settings'):
        collect(SteadyFace(), ROBOT, bag, SAMPLES, 3, resume=True, sampler=_active(take, settings=other))
    with pytest.raises(BagError, match="strategy 'active', not 'random'"):
        collect(SteadyFace(), ROBOT, bag, SAMPLES, 3, resume=True)


def test_fewer_samples_than_one_round_is_refused(tmp_path):
    with pytest.raises(ValueError, match='smaller than one round'):
        _active(write_take(tmp_path / 'take.csv'), samples=59)


@pytest.mark.parametrize('name,content,needle', [
    ('alex_rom_4.csv', None, 'held out for evaluation'),
    ('notes.txt', 'hello\n', 'not a Live Link Face take'),
    ('bad.csv', 'Timecode,BlendShapeCount,EyeBlinkLeft\n00:00:00:00.000,1,0.5\n', 'missing'),
    ('short.csv', 'SHORT', 'calibration'),
])
def test_a_prior_that_is_not_a_usable_take_is_refused(tmp_path, name, content, needle):
    path = tmp_path / name
    if content == 'SHORT':
        write_take(path, seconds=0.5)        # no frame after the calibration second
    elif content is None:
        write_take(path)
    else:
        path.write_text(content)
    with pytest.raises(PriorError, match=needle) as info:
        _active(path)
    assert str(path) in str(info.value)


def test_random_strategy_takes_no_prior(tmp_path):
    with pytest.raises(ValueError, match='only by --strategy active'):
        make_sampler('random', ROBOT, 0, 100, priors=[write_take(tmp_path / 't.csv')])


COMMITTEE = ActiveSettings(first_round=60, round_size=40, epochs=3, hidden=16, depth=1, threads=1,
                           random_share=0.25, prior_share=0.25, disagreement_share=0.5,
                           committee=3, pool=5)


def test_a_committee_share_draws_where_the_members_disagree(tmp_path):
    take = write_take(tmp_path / 'take.csv')
    bag = tmp_path / 'bag'
    collect(SteadyFace(), ROBOT, bag, 140, 3, sampler=_active(take, 140, COMMITTEE))
    data = load_collection_bag(bag)
    assert not ROBOT.violations(data.commands).any()
    meta = bag_custom_data(bag)
    stored = json.loads(meta['strategy_settings'])
    assert (stored['disagreement_share'], stored['committee'], stored['pool']) == (0.5, 3, 5)
    rounds = json.loads(meta['strategy_rounds'])
    assert [(r['random'], r['prior'], r['disagreement'], r['error'])
            for r in rounds] == [(10, 10, 20, 0)] * 2
    # The picks come from the committee's random pool, drawn by the members' spread: they sit
    # higher in that spread than the pool does.
    sampler = _active(take, 140, COMMITTEE)
    split = SplitData.from_collection(replace(data, commands=data.commands[:60],
                                              observed=data.observed[:60]), 3)
    members = [sampler._train(split, 1).model, *sampler._committee(split, 1)]
    assert len(members) == 3
    picks = sampler._disagreement(members, 20, 60)
    pool = ROBOT.make_safe(ROBOT.sample_commands(np.random.default_rng([3, 60, 2]), 100))

    def spread(commands):
        x = torch.as_tensor(ROBOT.normalise(commands), dtype=torch.float32)
        with torch.no_grad():
            p = torch.stack([m(x) for m in members]).numpy()
        return p[:, :, ROBOT.blendshape_indices].var(axis=0).sum(axis=1)

    assert spread(picks).mean() > np.median(spread(pool))
    assert {tuple(row) for row in picks} <= {tuple(row) for row in pool}


def test_without_a_committee_bags_store_the_settings_as_before(tmp_path):
    # a bag collected before the committee existed must still resume: same stored settings
    stored = json.loads(make_sampler('active', ROBOT, 3, SAMPLES, settings=SETTINGS)
                        .metadata()['strategy_settings'])
    assert not {'disagreement_share', 'committee', 'pool'} & set(stored)
    with pytest.raises(ValueError, match='committee of at least 2'):
        ActiveSettings(random_share=0.3, disagreement_share=0.3, committee=1).check()
    with pytest.raises(ValueError, match='sum to <= 1'):
        ActiveSettings(random_share=0.6, prior_share=0.4, disagreement_share=0.1).check()
