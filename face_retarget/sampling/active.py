"""Active collection: collect in rounds, each chosen by a surrogate trained on what came before.

Round 0 is the paper's random rule (`first_round` samples, the same draws `random` makes).
Then, every `round_size` samples:

1. the surrogate is trained on everything collected so far, warm-started from the previous
   round's weights (a few epochs, `threads` torch threads);
2. the next batch is chosen: a share of random commands (coverage of the whole range), a share
   of commands solved for human-like targets from the prior (where retargeting will be asked
   to go; without a prior that share is drawn at random too), a share (none by default) where a
   committee of surrogates disagrees most (query by committee: `committee` - 1 more members,
   each trained on a bootstrap resample of the same samples; from a pool of `pool` random
   commands per chosen one, each is drawn with probability proportional to the members'
   variance over the robot's blendshapes, so the batch spreads over the unsure regions rather
   than piling into the single most unsure one), and the rest (none by default) near the
   validation samples the surrogate predicts worst (where it is least sure), the prior's and
   the worst-predicted with Gaussian exploration noise in normalised units. On the virtual
   face the worst-predicted share made both robot and human BD worse than random at 3,000
   samples, which is why it is off by default. The committee share is off too: at 5,000
   samples, 0.4 of each round in place of random draws (no prior) gave robot BD 0.603 and
   human BD 1.577 against random's 0.599 and 1.605, no gain; in place of random draws beside
   the prior (0.2 random, 0.4 prior, 0.4 committee) robot 0.692 and human 1.405 against the
   default's 0.674 and 1.396, worse (committee of 4, pool 10; the learning-curve study's
   targets and training, 2026-12-19);
3. every row is made safe (rounded, clipped, skin rule) and the batch is shuffled, so that a
   collection that stops inside a round still has the round's mixture.

Resuming is exact: each round's plan and the surrogate it came from are kept in the bag folder
(`active_state.pt`, replaced atomically before the round is sent), so an interrupted round
goes on with the commands it had planned, and the next round warm-starts from the same weights.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from face_retarget.data.bagio import BagError
from face_retarget.data.collection import sample_commands_at
from face_retarget.data.dataset import CollectionData, load_collection_bag
from face_retarget.face.robot import RobotDescription
from face_retarget.method.model import ModelBundle, SurrogateMLP
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import default_solver_settings
from face_retarget.method.training import SplitData, TrainConfig, TrainResult, train_network
from face_retarget.sampling.prior import HumanPrior

STATE_FILE = 'active_state.pt'


@dataclass(frozen=True)
class ActiveSettings:
    """How an active collection chooses its rounds (stored in the bag; a resume must match)."""

    # Random samples before the first surrogate. 2000: a surrogate of 1000 samples solves the
    # prior's faces too poorly for its commands to pay. With 1000, active's 2000-sample models
    # were worse than random's on the robot targets on both faces tried (1.166x and 1.260x of
    # random-20000's BD, random 1.121x and 1.148x); with 2000, its 5000-sample model read robot
    # and human BD 0.482 / 1.326 (1000: 0.479 / 1.348) on the default face and 0.363 / 2.955
    # (0.365 / 2.974) on other20 (the learning-curve study's training and targets, seed 0,
    # 2026-12-25).
    first_round: int = 2000
    round_size: int = 1000        # samples per later round
    random_share: float = 0.6     # of each round: the paper's random rule (coverage)
    prior_share: float = 0.4      # ... solved for prior targets (random's, without a prior)
    disagreement_share: float = 0.0   # ... where a committee of surrogates disagrees most
    committee: int = 4            # members of that committee (the round's surrogate included)
    pool: int = 10                # random candidates per command the committee chooses
    noise: float = 0.1            # exploration noise (std, normalised units, range 2)
    epochs: int = 40              # per warm-started round (three times that for a cold start)
    threads: int = 2              # torch threads while a round trains
    hidden: int = 128             # the rounds' surrogate (the default grid's faster config)
    depth: int = 3
    lr: float = 2e-3
    batch: int = 128

    def check(self) -> None:
        """ValueError naming the setting out of range."""
        if self.first_round < 30 or self.round_size < 1:
            raise ValueError('active: first round needs at least 30 samples (to train on), '
                             'rounds at least 1')
        shares = (self.random_share, self.prior_share, self.disagreement_share)
        if not (all(0 <= v <= 1 for v in shares) and sum(shares) <= 1 + 1e-9):
            raise ValueError('active: random, prior and disagreement shares must be in [0, 1] '
                             'and sum to <= 1')
        if self.disagreement_share and (self.committee < 2 or self.pool < 1):
            raise ValueError('active: a disagreement share needs a committee of at least 2 and '
                             'a pool of at least 1 candidate per command')
        if self.noise < 0 or self.epochs < 1 or self.threads < 1:
            raise ValueError('active: noise must be >= 0, epochs and threads >= 1')

    def round_start(self, k: int) -> int:
        """First sample of round k (round 0 is the random first round)."""
        return 0 if k == 0 else self.first_round + (k - 1) * self.round_size

    def round_of(self, sample: int) -> int:
        """The round sample `sample` belongs to."""
        return 0 if sample < self.first_round else 1 + (sample - self.first_round) // self.round_size

    def rounds_for(self, samples: int) -> int:
        """How many rounds a collection of `samples` has (the last one possibly cut short)."""
        return self.round_of(samples - 1) + 1


def check_samples(settings: ActiveSettings, samples: int) -> None:
    """ValueError when `samples` does not reach past one round."""
    if samples < settings.first_round:
        raise ValueError(f'--strategy active collects a first round of {settings.first_round} '
                         f'random samples before it trains; --samples {samples} is smaller than '
                         'one round (lower --first-round or collect more)')


@dataclass
class _State:
    """The latest planned round: where it starts, its commands, the surrogate that chose them."""

    round: int
    start: int
    plan: NDArray[np.float64]
    model: dict[str, torch.Tensor]
    rounds: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class ActiveSampler:
    """The `active` strategy as a `data.collection.CommandSampler`."""

    robot: RobotDescription
    seed: int
    settings: ActiveSettings = field(default_factory=ActiveSettings)
    prior: HumanPrior | None = None
    progress: Callable[[str], None] | None = None     # one line per round
    name: str = 'active'
    sidecars: tuple[str, ...] = (STATE_FILE,)

    def __post_init__(self) -> None:
        self.settings.check()
        self.bag: Path | None = None
        self.state: _State | None = None

    # ---- the CommandSampler protocol -----------------------------------------------------
    def open(self, bag: Path, previous: dict[str, str], done: int) -> None:
        """Check a resumed bag's settings and prior, and restore the last round's plan."""
        self.bag = bag
        mine = self.metadata()
        for key, what in (('strategy_settings', 'settings'), ('strategy_prior', 'prior')):
            if previous and previous.get(key, '') != mine[key]:
                raise BagError(f'{bag}: collected with active {what} {previous.get(key, "")}, '
                               f'not {mine[key]}; refusing to mix')
        path = bag / STATE_FILE
        if path.exists():
            raw = torch.load(path, weights_only=True)
            self.state = _State(int(raw['round']), int(raw['start']),
                                raw['plan'].numpy().astype(np.float64), raw['model'],
                                json.loads(raw['rounds']))
        k = self.settings.round_of(done)
        inside = done != self.settings.round_start(k)
        if k > 0 and inside and (self.state is None or self.state.round != k):
            raise BagError(f'{bag}: stopped inside active round {k} and {STATE_FILE} does not hold '
                           "that round's plan: it cannot be continued exactly")

    def next_commands(self, start: int, limit: int) -> NDArray[np.float64]:
        """The next rows of the current round, planning a new round at its first sample."""
        k = self.settings.round_of(start)
        end = self.settings.round_start(k + 1)
        count = min(limit, end - start)
        if k == 0:
            return sample_commands_at(self.robot, self.seed, start, count)
        if self.state is None or self.state.round != k:
            self._plan_round(k)
        assert self.state is not None
        offset = start - self.state.start
        return self.state.plan[offset:offset + count]

    def metadata(self) -> dict[str, str]:
        """Strategy, settings, prior and the rounds so far (with their training times)."""
        prior = ('none' if self.prior is None else
                 f'{",".join(self.prior.sources)} ({self.prior.fingerprint})')
        rounds = [] if self.state is None else self.state.rounds
        return {
            'strategy': self.name,
            'sampling': 'active rounds: random first round, then random / solved for the prior '
                        '/ near the worst-predicted samples, with noise; made safe',
            'strategy_settings': json.dumps(self._stored_settings(), sort_keys=True),
            'strategy_prior': prior,
            'strategy_rounds': json.dumps(rounds),
            'strategy_train_seconds': f'{sum(r["train_seconds"] for r in rounds):.1f}',
        }

    def _stored_settings(self) -> dict[str, Any]:
        """The settings as bags store them: without a committee, exactly as before there was
        one (so that a bag collected then still resumes)."""
        stored = asdict(self.settings)
        if not self.settings.disagreement_share:
            for key in ('disagreement_share', 'committee', 'pool'):
                stored.pop(key)
        return stored

    # ---- one round ---------------------------------------------------------------------------
    def _plan_round(self, k: int) -> None:
        start = self.settings.round_start(k)
        if self.bag is None:
            raise RuntimeError('ActiveSampler.open() was not called')
        data = load_collection_bag(self.bag)
        if len(data) != start:
            raise BagError(f'{self.bag}: holds {len(data)} samples; active round {k} starts at '
                           f'{start}')
        begin = time.perf_counter()
        split = SplitData.from_collection(data, self.seed)
        trained = self._train(split, k)
        model = trained.model
        members = [model, *self._committee(split, k)] if self.settings.disagreement_share else []
        seconds = time.perf_counter() - begin
        plan, parts = self._choose(model, data, split, start, members)
        rounds = [] if self.state is None else list(self.state.rounds)
        rounds.append({'round': k, 'start': start, 'trained_on': start,
                       'train_seconds': round(seconds, 2), 'epochs': trained.epochs,
                       'val_loss': float(f'{trained.val_loss:.6g}'), **parts})
        self.state = _State(k, start, plan, {n: v.detach().clone() for n, v in
                                             model.state_dict().items()}, rounds)
        self._save_state()
        if self.progress is not None:
            self.progress(f'active round {k}: trained on {start} samples in {seconds:.1f} s '
                          f'({trained.epochs} epochs, val loss {trained.val_loss:.6f}); next '
                          f'{plan.shape[0]}: ' + ', '.join(f'{v} {n}' for n, v in parts.items()))

    def _committee(self, split: SplitData, k: int) -> list[SurrogateMLP]:
        """The other members: each trained like the round's surrogate (warm-started from the
        same weights) on its own bootstrap resample of the training samples."""
        members = []
        for m in range(1, self.settings.committee):
            rng = np.random.default_rng([self.seed, k, m, 3])
            resample = rng.choice(split.train, split.train.size, replace=True)
            members.append(self._train(split, k, train=resample, member=m).model)
        return members

    def _train(self, split: SplitData, k: int, train: NDArray[np.int64] | None = None,
               member: int = 0) -> TrainResult[SurrogateMLP]:
        """The round's surrogate (or committee `member` on `train`): warm-started from the last
        round's weights when there are any."""
        s = self.settings
        c = self.robot.num_actuators
        seed = self.seed + k + 1009 * member
        torch.manual_seed(seed)
        model = SurrogateMLP(c, 52, s.hidden, s.depth)
        warm = self.state is not None
        if self.state is not None:
            model.load_state_dict(self.state.model)
        epochs = s.epochs if warm else 3 * s.epochs
        config = TrainConfig(hidden=s.hidden, depth=s.depth, lr=s.lr if not warm else s.lr / 2,
                             batch=s.batch, max_epochs=epochs,
                             plateau_patience=max(2, epochs // 4),
                             early_stop_patience=max(3, epochs // 2))
        threads = torch.get_num_threads()
        torch.set_num_threads(s.threads)
        try:
            rows = split.train if train is None else train
            result = train_network(model, split.x[rows], split.y[rows],
                                   split.x[split.val], split.y[split.val], config, seed=seed)
        finally:
            torch.set_num_threads(threads)
        return result

    def _choose(self, model: SurrogateMLP, data: CollectionData, split: SplitData,
                start: int, members: list[SurrogateMLP]) -> tuple[NDArray[np.float64], dict[str, int]]:
        """The round's commands (shuffled) and how many came from each source."""
        s, robot = self.settings, self.robot
        rng = np.random.default_rng([self.seed, start, 1])
        size = s.round_size
        prior_share = s.prior_share if self.prior is not None else 0.0
        n_prior = round(size * prior_share)
        n_random = round(size * (s.random_share + s.prior_share - prior_share))
        n_disagree = min(round(size * s.disagreement_share), size - n_random - n_prior)
        n_error = size - n_random - n_prior - n_disagree
        rows = [sample_commands_at(robot, self.seed, start, n_random)]
        if n_disagree:
            rows.append(self._disagreement(members, n_disagree, start))
        if n_prior:
            assert self.prior is not None
            pick = rng.choice(self.prior.targets.shape[0], n_prior,
                              replace=self.prior.targets.shape[0] < n_prior)
            bundle = ModelBundle(model, robot, data.robot_default,
                                 {'solver': default_solver_settings()},
                                 {'train_set': {
                                     'x': torch.as_tensor(split.x[split.train], dtype=torch.float32),
                                     'y': torch.as_tensor(split.y[split.train], dtype=torch.float32)}})
            solved = Retargeter(bundle, kernel='torch').solve_normalised(self.prior.targets[pick])
            rows.append(self._explore(solved, rng))
        if n_error:
            # The validation samples were not trained on: their error says where it is unsure.
            with torch.no_grad():
                pred = model(torch.as_tensor(split.x[split.val], dtype=torch.float32)).numpy()
            idx = robot.blendshape_indices
            error = np.abs(pred[:, idx] - split.y[split.val][:, idx]).sum(axis=1) + 1e-9
            pick = rng.choice(split.val.size, n_error, p=error / error.sum())
            rows.append(self._explore(split.x[split.val][pick], rng))
        plan = np.concatenate(rows)[rng.permutation(size)]
        parts = {'random': n_random, 'prior': n_prior, 'error': n_error}
        return plan, parts | ({'disagreement': n_disagree} if s.disagreement_share else {})

    def _disagreement(self, members: list[SurrogateMLP], count: int,
                      start: int) -> NDArray[np.float64]:
        """`count` commands from a random pool, drawn where the committee disagrees most."""
        robot = self.robot
        rng = np.random.default_rng([self.seed, start, 2])
        pool = robot.sample_commands(rng, count * self.settings.pool)
        x = torch.as_tensor(robot.normalise(pool), dtype=torch.float32)
        with torch.no_grad():
            predictions = torch.stack([m(x) for m in members]).numpy()
        spread = predictions[:, :, robot.blendshape_indices].var(axis=0).sum(axis=1) + 1e-12
        pick = rng.choice(pool.shape[0], count, replace=False, p=spread / spread.sum())
        return robot.make_safe(pool[pick])

    def _explore(self, normalised: NDArray[np.float64],
                 rng: np.random.Generator) -> NDArray[np.float64]:
        """Noise in normalised units, then safe commands (range, rounding, skin rule)."""
        noisy = np.clip(normalised + rng.normal(0.0, self.settings.noise, normalised.shape), -1, 1)
        return self.robot.make_safe(self.robot.denormalise(noisy))

    def _save_state(self) -> None:
        assert self.bag is not None and self.state is not None
        st = self.state
        path = self.bag / STATE_FILE
        tmp = path.with_suffix('.tmp')
        torch.save({'round': st.round, 'start': st.start,
                    'plan': torch.as_tensor(st.plan), 'model': st.model,
                    'rounds': json.dumps(st.rounds)}, tmp)
        with open(tmp, 'rb') as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
