"""Learning curves: accuracy against samples (and robot hours) for each sampling strategy.

Each strategy collects once, up to the largest size; the model of size n is trained on the
first n samples, which is the collection a run of n samples would have made (random draws
sample i from generator (seed, i); active's rounds do not depend on the total asked for).
Active's first round is random's draws: where the readings repeat too, its points inside that
round are random's, not trained and scored again. A model records a digest of the samples it
was trained on and is trained again when its collection changed.
Every model is trained the same way (the same grid, no inverse network) and scored with
`surrogate_adam` on the same settled targets: the held-out split of one random collection of
its own seed that no model trained on (`evaluation.closed_loop.targets_split`, as
`evaluate --targets` does), and a human take held out from everything (alex_rom_4), with the
take's block-bootstrap intervals. The paper's baselines are scored once, trained on the
largest random collection.

Two models trained on the same samples differ (the split into training and validation, the
initial weights): at 5000 samples by about +-5% in robot BD across three seeds, more than a
goal's margin. So a point may hold `training_seeds` models, each split and initialised from its
own seed (`seeds()`); its BD is then the mean over them target by target, and the goals compare
those means with paired intervals. Every seed's model meets the same targets.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from face_retarget.data.bagio import bag_custom_data
from face_retarget.data.collection import CommandSampler, RandomSampler, collect
from face_retarget.data.dataset import (
    NO_TEST_SPLIT,
    CollectionData,
    load_collection_bag,
    recorded_split,
)
from face_retarget.data.livelink import read_livelink_csv
from face_retarget.evaluation.closed_loop import (
    DEFAULT_HUMAN_SAMPLES,
    EvaluationResult,
    MethodResult,
    evaluate_methods,
    human_take,
    model_mean,
    take_interval,
    targets_split,
)
from face_retarget.evaluation.methods import BASELINES, build_methods
from face_retarget.evaluation.metrics import DEFAULT_BLOCK_SECONDS, IntervalRule, MeanCI
from face_retarget.face.backend import FaceBackend, TimedFace, has_observe
from face_retarget.face.robot import RobotDescription
from face_retarget.method.distillation import DEFAULT_DISTIL_ROUNDS, DEFAULT_TEACHERS, KEPT_DISTILLED
from face_retarget.method.model import ModelBundle, load_model, save_model
from face_retarget.method.saturation import dead_outputs
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import SolverSettings
from face_retarget.method.training import TrainConfig, fit_model
from face_retarget.sampling.active import ActiveSampler, ActiveSettings
from face_retarget.sampling.prior import load_prior

DEFAULT_SIZES = (1000, 2000, 5000, 10000, 20000)
DEFAULT_CURVE_DISTIL_TO = 20000   # each model: its n samples + 20000 - n pseudo (the paper's 20k)
SECONDS_PER_SAMPLE_OVERHEAD = 1.0    # without measured robot time: 1 s + settle time a sample
# Training seed k of a point is split_seed + k * stride: far from the teachers' (seed + k * 7919)
# and the born-again students' (seed + round) seeds of the other models of the same point.
TRAINING_SEED_STRIDE = 1000
DEFAULT_TRAINING_SEEDS = 1


@dataclass
class CurveSpec:
    """What the study runs: sizes, strategies, data and training."""

    sizes: Sequence[int] = DEFAULT_SIZES
    strategies: Sequence[str] = ('random', 'active')
    prior: Path | None = None               # alex_rom_3: what active may learn from
    human: Path | None = None               # alex_rom_4: held out, scored only
    collect_seed: int = 0
    targets_samples: int = 5000             # the robot targets' collection (its test split scored)
    targets_seed: int = 1000
    split_seed: int = 0
    configs: Sequence[TrainConfig] = (TrainConfig(hidden=128, depth=3, lr=3e-3, batch=256),)
    baseline_configs: Sequence[TrainConfig] = ()     # the inverse network of the baselines
    active: ActiveSettings = field(default_factory=ActiveSettings)
    human_samples: int = DEFAULT_HUMAN_SAMPLES
    block_seconds: float = DEFAULT_BLOCK_SECONDS
    baselines: bool = True
    solver: SolverSettings | None = None             # recorded in every model (default: the package's)
    distil_to: int = 0      # pseudo-samples of an additive teacher up to this many in all (0: none)
    teachers: int = DEFAULT_TEACHERS    # whose mean labels them
    distil_rounds: int = DEFAULT_DISTIL_ROUNDS   # born-again rounds after the first student
    workers: int = 1        # processes that train a model's configurations and teachers at once
    training_seeds: int = DEFAULT_TRAINING_SEEDS    # models per point, each from its own seed
    # Scored on the targets' collection, a model holds out no test split: n samples, 90% of
    # them to train on and 10% to validate (the paper's 8:1:1 left 10% of a collection unused).
    split_ratios: tuple[float, float, float] = NO_TEST_SPLIT

    def seeds(self) -> list[int]:
        """The training seeds of every point, `split_seed` first (its model files keep the
        plain names, so a study of one seed reads the same files)."""
        return [self.split_seed + k * TRAINING_SEED_STRIDE for k in range(self.training_seeds)]

    def check(self) -> None:
        """ValueError for sizes the study cannot run."""
        if not self.sizes or min(self.sizes) < 30:
            raise ValueError('learning-curve sizes must be at least 30 samples')
        if self.distil_to < 0:
            raise ValueError(f'distil_to must be >= 0 samples, got {self.distil_to}')
        if self.teachers < 1:
            raise ValueError(f'teachers must be at least 1, got {self.teachers}')
        if self.distil_rounds < 0:
            raise ValueError(f'distil_rounds must be >= 0, got {self.distil_rounds}')
        if self.workers < 1:
            raise ValueError(f'workers must be at least 1, got {self.workers}')
        if self.training_seeds < 1:
            raise ValueError(f'training_seeds must be at least 1, got {self.training_seeds}')
        if 'active' in self.strategies and max(self.sizes) < self.active.first_round:
            raise ValueError(f'learning-curve sizes up to {max(self.sizes)} never leave the '
                             f'active first round ({self.active.first_round} random samples)')

    def pseudo_samples(self, samples: int) -> int:
        """Teacher-labelled samples a model of `samples` real ones learns from besides them."""
        return max(0, self.distil_to - samples)


@dataclass
class CurvePoint:
    """One model: its strategy and size, robot time, and its scores."""

    strategy: str
    samples: int
    robot_hours: float
    robot_time_measured: bool
    rounds_train_seconds: float
    model_train_seconds: float
    robot: dict[str, MeanCI]      # 'bd', 'wbd' on the robot targets
    human: dict[str, MeanCI]      # ... on the held-out human take
    surrogate: str = 'paper'      # 'paper' (no distillation asked), 'distilled[, k rounds]', 'plain kept'
    seeds: tuple[int, ...] = ()   # the training seeds of its models
    seed_bd: dict[str, tuple[float, ...]] = field(default_factory=dict)  # 'robot', 'human': each model's BD
    # 'robot', 'human': BD per target, the mean over the seeds' models (for paired ratios)
    bd_per_target: dict[str, np.ndarray] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Plain data for the results JSON."""
        return {'strategy': self.strategy, 'samples': self.samples,
                'robot_hours': self.robot_hours, 'robot_time_measured': self.robot_time_measured,
                'rounds_train_seconds': self.rounds_train_seconds,
                'model_train_seconds': self.model_train_seconds, 'surrogate': self.surrogate,
                'training_seeds': list(self.seeds),
                **{f'robot_{k}': [v.mean, v.ci] for k, v in self.robot.items()},
                **{f'human_{k}': [v.mean, v.ci] for k, v in self.human.items()},
                **{f'{k}_bd_per_seed': list(v) for k, v in self.seed_bd.items()}}


@dataclass
class CurveResult:
    """The study: every point, the baselines (largest random collection), and how it ran."""

    spec: CurveSpec
    points: list[CurvePoint]
    baselines: list[EvaluationResult]
    settle: str
    targets_label: str
    human_label: str
    seconds: dict[str, float]
    rules: dict[str, IntervalRule] = field(default_factory=dict)   # 'robot', 'human' targets' intervals

    def point(self, strategy: str, samples: int) -> CurvePoint | None:
        """The point of that strategy and size, if it was run."""
        return next((p for p in self.points if p.strategy == strategy and p.samples == samples),
                    None)


Say = Callable[[str], None]


def _sampler(name: str, robot: RobotDescription, spec: CurveSpec, say: Say) -> CommandSampler:
    if name == 'random':
        return RandomSampler(robot, spec.collect_seed)
    if name != 'active':
        raise ValueError(f'unknown strategy {name!r}')
    prior = load_prior([spec.prior]) if spec.prior is not None else None
    return ActiveSampler(robot, spec.collect_seed, spec.active, prior, progress=say)


def _prefix(data: CollectionData, n: int) -> CollectionData:
    """The first n samples: what a collection of n samples would have been."""
    return replace(data, commands=data.commands[:n], observed=data.observed[:n])


def _robot_seconds(meta: dict[str, str], robot: RobotDescription, n: int,
                   total: int) -> tuple[float, bool]:
    """Robot time of the first n samples: measured (a timed face), else 1 s + settle time each."""
    if meta.get('robot_seconds'):
        return float(meta['robot_seconds']) * n / total, True
    return n * (SECONDS_PER_SAMPLE_OVERHEAD + robot.settle_time), False


def _rounds_seconds(meta: dict[str, str], n: int) -> float:
    rounds = json.loads(meta.get('strategy_rounds') or '[]')
    return float(sum(r['train_seconds'] for r in rounds if r['start'] < n))


def _surrogate_kind(bundle: ModelBundle) -> str:
    """Which surrogate a curve model holds: the paper's training, distilled (with how many
    born-again rounds kept), or plain kept."""
    record = bundle.metadata['training'].get('distillation')
    if not record:
        return 'paper'
    if record.get('kept') != KEPT_DISTILLED:
        return 'plain kept'
    rounds = int(record.get('rounds_kept', 0))
    return f'distilled, {rounds} round{"s" if rounds > 1 else ""}' if rounds else 'distilled'


def _surrogate_kinds(kinds: Sequence[str]) -> str:
    """The surrogate column of a point: its models' kind, or each kind with its count when
    the seeds' models differ."""
    counts = {kind: kinds.count(kind) for kind in dict.fromkeys(kinds)}
    if len(counts) == 1:
        return kinds[0]
    return '; '.join(f'{kind} x{count}' for kind, count in counts.items())


def _teaching(pseudo: int, teachers: int, rounds: int) -> tuple[int, int, int]:
    """(pseudo-samples, teachers, born-again rounds) as compared: without pseudo-samples no
    teacher or round counts."""
    return (pseudo, teachers, rounds) if pseudo else (0, 0, 0)


def _recorded_teaching(bundle: ModelBundle) -> tuple[int, int, int]:
    """How many teacher-labelled samples a model learnt from besides its own, from how many
    teachers, with how many born-again rounds asked ((0, 0, 0): none; files from before
    ensembles had one teacher, and from before rounds none)."""
    record = bundle.metadata['training'].get('distillation') or {}
    return _teaching(int(record.get('pseudo_samples', 0)), int(record.get('teachers', 1)),
                     int(record.get('rounds', 0)))


def _teaching_label(teaching: tuple[int, int, int]) -> str:
    pseudo, teachers, rounds = teaching
    return (f'{pseudo} pseudo-samples of {teachers} teacher(s) and {rounds} born-again round(s)'
            if pseudo else 'no pseudo-samples')


FIRST_ROUND_OF_RANDOM = "random's model (active's first round)"


def _first_round_point(name: str, n: int, spec: CurveSpec, data: CollectionData,
                       collected: dict[str, tuple[Path, dict[str, str], CollectionData]],
                       points: Sequence[CurvePoint]) -> CurvePoint | None:
    """Random's point of n samples, when active's first n are exactly random's samples.

    Active's first round is the random rule's draws; on a face whose readings repeat (settled
    readings, the same face seed) its first n samples are then random's, commands and readings
    alike, and so would every model trained on them be. Scoring them again would only add the
    scoring face's camera noise as a difference. A real robot's readings never repeat, so there
    each strategy keeps its own models.
    """
    if name != 'active' or n > spec.active.first_round or 'random' not in collected:
        return None
    random_point = next((p for p in points if p.strategy == 'random' and p.samples == n), None)
    other = collected['random'][2]
    if (random_point is None or len(other) < n
            or not np.array_equal(data.commands[:n], other.commands[:n])
            or not np.array_equal(data.observed[:n], other.observed[:n])):
        return None
    return random_point


def samples_digest(data: CollectionData) -> str:
    """A short digest of a collection's commands and readings: what a curve model records
    it was trained on, so that a model file outliving its collection is not reused."""
    digest = hashlib.sha256()
    for array in (data.commands, data.observed):
        digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return digest.hexdigest()[:16]


def _ratios_label(ratios: Sequence[float]) -> str:
    return ':'.join(f'{r:g}' for r in ratios)


def model_file(spec: CurveSpec, name: str, n: int, seed: int) -> str:
    """The file of strategy `name`'s model of n samples and training seed `seed`."""
    return f'model_{name}_{n}.pt' if seed == spec.split_seed else f'model_{name}_{n}_seed{seed}.pt'


def _model(spec: CurveSpec, robot: RobotDescription, out: Path, name: str, bag: Path,
           data: CollectionData, n: int, seed: int, with_baselines: bool,
           say: Say) -> tuple[ModelBundle, CollectionData]:
    """The model of the first n samples (trained, or the one an earlier run saved)."""
    model_path = out / model_file(spec, name, n, seed)
    subset = _prefix(data, n)
    wanted = _teaching(spec.pseudo_samples(n), spec.teachers, spec.distil_rounds)
    digest = samples_digest(subset)
    if model_path.exists():
        saved = load_model(model_path, robot=robot)
        recorded = _recorded_teaching(saved)
        recorded_seed = saved.metadata['training'].get('split_seed')
        recorded_ratios = recorded_split(saved.metadata['training'])
        # files from before the digest was recorded cannot tell: they are taken as they are
        recorded_digest = saved.metadata['training'].get('samples_digest', digest)
        # the first difference found is the one said; none: the file is this model
        reasons = [
            # the baselines' model must carry the inverse network they are compared with
            (with_baselines and bool(spec.baseline_configs)
             and 'inverse_nn' not in saved.extra_state, 'no inverse network for the baselines'),
            (recorded != wanted, f'{_teaching_label(recorded)}, not {_teaching_label(wanted)}'),
            (recorded_seed != seed, f'training seed {recorded_seed}, not {seed}'),
            (recorded_ratios != spec.split_ratios,
             f'split {_ratios_label(recorded_ratios)}, not {_ratios_label(spec.split_ratios)}'),
            (recorded_digest != digest,
             f'other samples (digest {recorded_digest}, not {digest}: {bag} changed)'),
            (_unrepaired_dead_output(saved),
             'a dead output, from before training refit dead outputs'),
        ]
        why = next((reason for differs, reason in reasons if differs), None)
        if why is None:
            return saved, subset
        say(f'learning curves: {model_path.name} was trained with {why}: training it again')
    say(f'learning curves: training on {n} samples of {name} (training seed {seed})')
    begin = time.perf_counter()
    bundle = fit_model(subset, spec.configs, spec.baseline_configs if with_baselines else (),
                       seed=seed, solver=spec.solver, distil=spec.pseudo_samples(n),
                       teachers=spec.teachers, distil_rounds=spec.distil_rounds,
                       workers=spec.workers, split_ratios=spec.split_ratios)
    bundle.metadata['training']['seconds'] = round(time.perf_counter() - begin, 1)
    bundle.metadata['training']['prefix_of'] = f'{bag} (first {n} samples)'
    bundle.metadata['training']['samples_digest'] = digest
    save_model(model_path, bundle)
    return bundle, subset


def _unrepaired_dead_output(saved: ModelBundle) -> bool:
    """Whether a saved model predates the dead-output refit (`method.saturation`) and has a
    dead output on its own training samples: such a file is not what training makes now."""
    if 'dead_outputs' in saved.metadata['training']:
        return False
    train_set = saved.extra_state['train_set']
    return bool(dead_outputs(saved.surrogate, train_set['x'].numpy(), train_set['y'].numpy()))


def _scoring_copy(face: FaceBackend) -> FaceBackend:
    """A copy of `face` to score one model on (the face itself when it cannot be copied).

    A virtual face draws its camera noise in the order it is read, so a model's BD would
    depend on how many models were scored before it, and a saved model would read
    differently in a larger study. Each model reading a copy of the same untouched face meets
    the same noise (common random numbers: the comparisons between models are paired in the
    noise too). A face that cannot be copied (a real robot's link) is read as it is.
    """
    try:
        return copy.deepcopy(face)
    except (TypeError, copy.Error):
        return face


def run_curves(spec: CurveSpec, robot: RobotDescription,
               face: Callable[[], FaceBackend | TimedFace], scoring_face: FaceBackend,
               out: Path, say: Say = lambda line: None) -> CurveResult:
    """Collect (or resume) each strategy's bag, train a model per size, score them all.

    `face()` makes the face to collect from; `scoring_face` reads the models' commands, each
    model from a copy of it as it stood at the start (see `_scoring_copy`).
    Bags and models in `out` are reused, so a stopped study goes on where it was.
    """
    spec.check()
    if spec.human is None:
        raise ValueError('the learning curves need a held-out human take')
    pristine = _scoring_copy(scoring_face)   # never read itself
    out.mkdir(parents=True, exist_ok=True)
    sizes = sorted(set(spec.sizes))
    seconds: dict[str, float] = {}
    probe = face()
    settle = 'observe' if has_observe(probe) else None    # settled readings when the face has them
    start = time.perf_counter()
    targets_bag = out / 'targets'
    collect(probe, robot, targets_bag, spec.targets_samples, spec.targets_seed,
            resume=targets_bag.exists(), settle=settle)
    targets = load_collection_bag(targets_bag)
    recording = read_livelink_csv(spec.human)
    human, times = human_take(recording, spec.human_samples)
    interval = take_interval(times, spec.block_seconds, spec.human.name)
    seconds['targets'] = time.perf_counter() - start
    points: list[CurvePoint] = []
    baselines: list[EvaluationResult] = []
    used_settle, n_targets = '', 0
    collected: dict[str, tuple[Path, dict[str, str], CollectionData]] = {}
    for name in spec.strategies:
        start = time.perf_counter()
        bag = out / name
        say(f'learning curves: collecting {max(sizes)} samples, strategy {name}')
        result = collect(face(), robot, bag, max(sizes), spec.collect_seed, resume=bag.exists(),
                         settle=settle, sampler=_sampler(name, robot, spec, say))
        used_settle = result.settle
        seconds[f'collect {name}'] = time.perf_counter() - start
        collected[name] = (bag, bag_custom_data(bag), load_collection_bag(bag))
    rules = {'robot': IntervalRule(), 'human': interval}
    # Smallest sizes first, strategies side by side: the goals' points come early.
    for n in sizes:
        for name, (bag, meta, data) in collected.items():
            start = time.perf_counter()
            same = _first_round_point(name, n, spec, data, collected, points)
            if same is not None:
                robot_seconds, measured = _robot_seconds(meta, robot, n, len(data))
                points.append(replace(same, strategy=name, robot_hours=robot_seconds / 3600.0,
                                      robot_time_measured=measured,
                                      rounds_train_seconds=_rounds_seconds(meta, n),
                                      surrogate=FIRST_ROUND_OF_RANDOM))
                say(f'learning curves: {name} {n}: its first round, the same samples as random '
                    f"{n}: random's models and scores")
                continue
            scored: dict[str, list[MethodResult]] = {'robot': [], 'human': []}
            kinds, train_seconds = [], []
            for k, seed in enumerate(spec.seeds()):
                with_baselines = (spec.baselines and name == 'random' and n == max(sizes)
                                  and k == 0)
                bundle, subset = _model(spec, robot, out, name, bag, data, n, seed,
                                        with_baselines, say)
                # the targets' split is the study's, whatever the model's training seed
                split = targets_split(Retargeter(bundle), subset, targets,
                                      split_seed=spec.split_seed)
                names = ['surrogate_adam']
                if with_baselines:
                    names = [m for m in BASELINES if m != 'inverse_nn'
                             or 'inverse_nn' in bundle.extra_state] + names
                methods = build_methods(split.context, names)
                scorer = _scoring_copy(pristine)
                on_robot = evaluate_methods(methods, split.test_targets, scorer, robot,
                                            split.robot_default, split.weights,
                                            label=f'robot targets ({targets_bag.name})')
                on_human = evaluate_methods(methods, human, scorer, robot,
                                            split.robot_default, split.weights,
                                            label=f'human take {spec.human.name}',
                                            interval=interval)
                if with_baselines:
                    baselines = [on_robot, on_human]
                scored['robot'].append(on_robot.methods['surrogate_adam'])
                scored['human'].append(on_human.methods['surrogate_adam'])
                kinds.append(_surrogate_kind(bundle))
                train_seconds.append(float(bundle.metadata['training'].get('seconds', 0.0)))
                n_targets = split.test_targets.shape[0]
            (ours_r, per_r), (ours_h, per_h) = (model_mean(scored[w], rules[w])
                                                 for w in ('robot', 'human'))
            robot_seconds, measured = _robot_seconds(meta, robot, n, len(data))
            points.append(CurvePoint(
                name, n, robot_seconds / 3600.0, measured, _rounds_seconds(meta, n),
                float(np.mean(train_seconds)), ours_r, ours_h, _surrogate_kinds(kinds),
                tuple(spec.seeds()),
                {w: tuple(r.bd.mean for r in results) for w, results in scored.items()},
                {'robot': per_r, 'human': per_h}))
            of = f' (mean of {len(kinds)} training seeds)' if len(kinds) > 1 else ''
            say(f'learning curves: {name} {n}{of}: robot BD {ours_r["bd"]}, wBD '
                f'{ours_r["wbd"]}; human BD {ours_h["bd"]}, wBD {ours_h["wbd"]}')
            seconds[f'models {name}'] = seconds.get(f'models {name}', 0.0) + (
                time.perf_counter() - start)
    return CurveResult(spec, points, baselines, used_settle,
                       f'{n_targets} held-out targets of a random collection of '
                       f'{len(targets)} (seed {spec.targets_seed})', spec.human.name, seconds,
                       rules)
