"""Training (paper, III-B): the surrogate MLP and, reused, the inverse-network baseline.

One loop serves both: Smooth L1 loss (delta 1) averaged over samples and outputs (eqs. 4-5),
Adam, learning rate x0.1 after `plateau_patience` epochs without validation improvement, early
stopping after `early_stop_patience` epochs without improvement, best-validation weights kept.
A grid search trains each configuration and keeps the one with the lowest validation loss.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from face_retarget.data.dataset import PAPER_SPLIT, CollectionData, model_split_indices, split_indices
from face_retarget.face.arkit import ARKIT_NAMES
from face_retarget.face.robot import RobotDescription
from face_retarget.method.distillation import (
    DEFAULT_BUMPS,
    DEFAULT_DISTIL_ROUNDS,
    DEFAULT_TEACHERS,
    KEPT_DISTILLED,
    Distillation,
    TeacherBuilder,
    TeacherEnsemble,
    label,
    pseudo_samples,
    student_seed,
    teacher_seed,
)
from face_retarget.method.grids import GRIDS, INVERSE_GRIDS, TrainConfig, describe_grid, grid_configs
from face_retarget.method.model import ModelBundle, SurrogateMLP
from face_retarget.method.saturation import refit_dead_outputs
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import SolverSettings, default_solver_settings
from face_retarget.method.solver.tuning import LrChoice, choose_lr

TRAINER = 'face_retarget.method.training.fit_model'
Progress = Callable[[str, int, int, float], None]   # (label, epoch, max_epochs, val_loss)
Net = TypeVar('Net', bound=nn.Module)
__all__ = ['GRIDS', 'INVERSE_GRIDS', 'MLPBuilder', 'SplitData', 'TrainConfig', 'TrainResult',
           'build_bundle', 'describe_grid', 'fit_model', 'grid_configs', 'grid_search', 'teach',
           'train_inverse', 'train_jobs', 'train_network', 'train_surrogate']


@dataclass
class TrainResult(Generic[Net]):
    """A trained network and how its training went."""

    model: Net                  # best-validation weights loaded, eval mode, on CPU
    config: TrainConfig
    val_loss: float
    best_epoch: int
    epochs: int
    seconds: float
    history: list[tuple[float, float]] = field(default_factory=list)  # (train, val) per epoch

    @property
    def stopped_early(self) -> bool:
        """Whether early stopping ended the run (not the epoch cap)."""
        return self.epochs < self.config.max_epochs

    def summary(self) -> dict[str, Any]:
        """What a model file records about this run."""
        return {
            'config': asdict(self.config),
            'val_loss': self.val_loss,
            'best_epoch': self.best_epoch,
            'epochs': self.epochs,
            'stopped': 'early stopping' if self.stopped_early else 'epoch cap',
            'seconds': round(self.seconds, 2),
        }


def _loss(model: nn.Module, x: torch.Tensor, y: torch.Tensor, batch: int = 4096) -> float:
    model.eval()
    total = 0.0
    with torch.no_grad():
        for k in range(0, x.shape[0], batch):
            pred = model(x[k:k + batch])
            total += float(nn.functional.smooth_l1_loss(pred, y[k:k + batch], beta=1.0,
                                                        reduction='sum'))
    return total / (x.shape[0] * y.shape[1])


def train_network(
    model: Net,
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_val: np.ndarray,
    y_val: np.ndarray,
    config: TrainConfig,
    *,
    seed: int = 0,
    device: str = 'cpu',
    progress: Progress | None = None,
) -> TrainResult[Net]:
    """Fit `model` (x -> y in [0, 1]) with Smooth L1; returns it with its best weights."""
    if x_train.shape[0] == 0 or x_val.shape[0] == 0:
        raise ValueError('training and validation sets must not be empty')
    start = time.perf_counter()
    gen = torch.Generator().manual_seed(seed)
    model = model.to(device)
    xt = torch.as_tensor(x_train, dtype=torch.float32, device=device)
    yt = torch.as_tensor(y_train, dtype=torch.float32, device=device)
    xv = torch.as_tensor(x_val, dtype=torch.float32, device=device)
    yv = torch.as_tensor(y_val, dtype=torch.float32, device=device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    # A plateau, for the lr decay as for early stopping: no epoch `min_improvement` below the
    # best so far (without it, ever smaller gains kept every config running to the cap).
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimiser, mode='min', factor=config.plateau_factor, patience=config.plateau_patience,
        threshold=config.min_improvement, threshold_mode='rel')
    best = float('inf')
    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    best_epoch = 0
    progress_loss, progress_epoch = float('inf'), 0    # the last 1% step
    history: list[tuple[float, float]] = []
    epoch = 0
    for epoch in range(1, config.max_epochs + 1):
        model.train()
        order = torch.randperm(xt.shape[0], generator=gen).to(device)
        running = 0.0
        for k in range(0, xt.shape[0], config.batch):
            idx = order[k:k + config.batch]
            optimiser.zero_grad(set_to_none=True)
            loss = nn.functional.smooth_l1_loss(model(xt[idx]), yt[idx], beta=1.0)
            loss.backward()
            optimiser.step()
            running += float(loss.detach()) * idx.shape[0]
        val = _loss(model, xv, yv)
        history.append((running / xt.shape[0], val))
        scheduler.step(val)
        if val < best:
            best, best_epoch = val, epoch
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        if val < progress_loss * (1.0 - config.min_improvement):
            progress_loss, progress_epoch = val, epoch
        if progress:
            progress(config.label(), epoch, config.max_epochs, val)
        if epoch - progress_epoch >= config.early_stop_patience:
            break
    model.load_state_dict(best_state)
    model = model.cpu().eval()
    return TrainResult(model, config, best, best_epoch, epoch, time.perf_counter() - start, history)


@dataclass(frozen=True)
class MLPBuilder:
    """A picklable `config -> SurrogateMLP(inputs, outputs, ...)`, for worker processes."""

    inputs: int
    outputs: int

    def __call__(self, config: TrainConfig) -> SurrogateMLP:
        """A fresh network of the config's architecture."""
        return SurrogateMLP(self.inputs, self.outputs, config.hidden, config.depth,
                            config.activation)


# Builders that can travel to a worker process (frozen dataclasses, no closures).
Builder = MLPBuilder | TeacherBuilder


def _train_in_worker(build: Builder, config: TrainConfig,
                     data: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                     seed: int, device: str) -> tuple[dict[str, torch.Tensor], TrainResult[nn.Module]]:
    torch.set_num_threads(1)    # one core per job: the workers are the parallelism
    torch.manual_seed(seed)
    result: TrainResult[nn.Module] = train_network(build(config), *data, config, seed=seed,
                                                   device=device)
    # the weights travel as a state dict; the parent rebuilds the network around them
    return result.model.state_dict(), dataclasses.replace(result, model=nn.Identity())


def train_jobs(
    build: Callable[[TrainConfig], Net],
    jobs: Sequence[tuple[TrainConfig, int]],
    data: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    *,
    device: str = 'cpu',
    progress: Progress | None = None,
    workers: int = 1,
) -> list[TrainResult[Net]]:
    """Train one network per (config, seed) job on `data`, in job order.

    With `workers` > 1 (and a picklable `build`: MLPBuilder, TeacherBuilder) the jobs train in
    that many processes at once, one torch thread each; `progress` then hears of each job once,
    when it is done. The results are the same as one at a time."""
    results: list[TrainResult[Net]] = []
    make = build        # typed as the caller's network, whatever isinstance narrows below
    if workers > 1 and len(jobs) > 1 and isinstance(build, Builder):
        import multiprocessing

        context = multiprocessing.get_context('spawn')   # no forked torch state
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context) as pool:
            futures = [pool.submit(_train_in_worker, build, c, data, s, device) for c, s in jobs]
            for (config, _), future in zip(jobs, futures):
                state, done = future.result()
                model = make(config)
                model.load_state_dict(state)
                model.eval()
                results.append(TrainResult(model, done.config, done.val_loss, done.best_epoch,
                                           done.epochs, done.seconds, done.history))
                if progress:
                    progress(config.label(), config.max_epochs, config.max_epochs,
                             results[-1].val_loss)
        return results
    for config, seed in jobs:
        torch.manual_seed(seed)   # same initial weights for the same architecture and seed
        results.append(train_network(build(config), *data, config, seed=seed, device=device,
                                     progress=progress))
    return results


def grid_search(
    configs: Sequence[TrainConfig],
    build: Callable[[TrainConfig], Net],
    data: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    *,
    seed: int = 0,
    device: str = 'cpu',
    progress: Progress | None = None,
    workers: int = 1,
) -> tuple[TrainResult[Net], list[TrainResult[Net]]]:
    """Train every config (same seed); the best is the lowest validation loss.

    `workers` > 1 trains the configurations in parallel processes (`train_jobs`)."""
    if not configs:
        raise ValueError('empty grid')
    results = train_jobs(build, [(c, seed) for c in configs], data, device=device,
                         progress=progress, workers=workers)
    return min(results, key=lambda r: r.val_loss), results


# ---- the surrogate and the inverse baseline on a collection ---------------------------------
@dataclass
class SplitData:
    """A collection's normalised commands and calibrated targets, split by seed (the paper's
    8:1:1 unless asked otherwise)."""

    x: NDArray[np.float64]           # (N, C) normalised commands
    y: NDArray[np.float64]           # (N, 52) calibrated targets
    train: NDArray[np.int64]
    val: NDArray[np.int64]
    test: NDArray[np.int64]
    seed: int

    @classmethod
    def from_collection(cls, data: CollectionData, seed: int,
                        ratios: tuple[float, float, float] = PAPER_SPLIT) -> SplitData:
        """Normalise and calibrate a collection and split it with `seed` in `ratios`."""
        train, val, test = split_indices(len(data), seed, ratios)
        return cls(data.robot.normalise(data.commands), data.targets, train, val, test, seed)

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The surrogate's (x_train, y_train, x_val, y_val): commands -> blendshapes."""
        return self.x[self.train], self.y[self.train], self.x[self.val], self.y[self.val]

    def inverse_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The inverse network's rows: blendshapes -> (x~ + 1) / 2, in [0, 1]."""
        u = (self.x + 1.0) / 2.0
        return self.y[self.train], u[self.train], self.y[self.val], u[self.val]


def train_surrogate(
    split: SplitData, configs: Sequence[TrainConfig], *, seed: int = 0, device: str = 'cpu',
    progress: Progress | None = None, workers: int = 1,
    extra: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[TrainResult[SurrogateMLP], list[TrainResult[SurrogateMLP]]]:
    """Grid-search the surrogate: normalised commands -> calibrated blendshapes.

    `extra` (x, y) rows join the training set only (a teacher's pseudo-samples); validation
    stays on the real split."""
    x_train, y_train, x_val, y_val = split.rows()
    if extra is not None:
        x_train, y_train = np.concatenate([x_train, extra[0]]), np.concatenate([y_train, extra[1]])
    return grid_search(
        configs,
        MLPBuilder(split.x.shape[1], 52),
        (x_train, y_train, x_val, y_val),
        seed=seed, device=device, progress=progress, workers=workers,
    )


def teach(split: SplitData, robot: RobotDescription, config: TrainConfig, pseudo: int, *,
          seed: int = 0, device: str = 'cpu', bump_count: int = DEFAULT_BUMPS,
          teachers: int = DEFAULT_TEACHERS,
          workers: int = 1) -> tuple[tuple[np.ndarray, np.ndarray], Distillation]:
    """Train `teachers` additive teachers on the real training split (`config`'s MLP and its
    optimiser, seeds `teacher_seed(seed, k)`, `workers` at a time) and label `pseudo`
    skin-safe random commands with their mean (`method.distillation`)."""
    start = time.perf_counter()     # no teachers: TeacherEnsemble refuses, before any training
    members = train_jobs(
        TeacherBuilder(split.x.shape[1], 52, bump_count),
        [(config, teacher_seed(seed, k)) for k in range(teachers)],
        split.rows(), device=device, workers=workers)
    ensemble = TeacherEnsemble([m.model for m in members])
    val_loss = _loss(ensemble, torch.as_tensor(split.x[split.val], dtype=torch.float32),
                     torch.as_tensor(split.y[split.val], dtype=torch.float32))
    rows = pseudo_samples(ensemble, robot, pseudo, seed)
    record = {'val_loss': val_loss, 'config': asdict(config),
              'members': [m.summary() for m in members]}
    return rows, Distillation(pseudo, bump_count, teachers, record, time.perf_counter() - start)


def _distilled(
    split: SplitData, robot: RobotDescription, configs: Sequence[TrainConfig], pseudo: int,
    plain: TrainResult[SurrogateMLP], plain_grid: list[TrainResult[SurrogateMLP]], *,
    seed: int, device: str, progress: Progress | None, workers: int, teachers: int,
    rounds: int,
) -> tuple[TrainResult[SurrogateMLP], list[TrainResult[SurrogateMLP]], Distillation]:
    """The distilled surrogate where it validates better than `plain` on the real samples,
    else `plain`; a teacher that validates no better than `plain` teaches nothing. Then up to
    `rounds` born-again students, each kept only while the validation loss falls."""
    extra, distillation = teach(split, robot, configs[0], pseudo, seed=seed, device=device,
                                teachers=teachers, workers=workers)
    distillation.plain_val_loss = plain.val_loss
    distillation.rounds = rounds
    if distillation.teacher['val_loss'] >= plain.val_loss:
        distillation.kept = 'plain: the teacher validated no better than the plain surrogate'
        return plain, plain_grid, distillation
    student, student_grid = train_surrogate(split, configs, seed=seed, device=device,
                                            progress=progress, workers=workers, extra=extra)
    distillation.student_val_loss = student.val_loss
    if student.val_loss >= plain.val_loss:
        distillation.kept = 'plain: the distilled surrogate validated no better'
        return plain, plain_grid, distillation
    distillation.kept = KEPT_DISTILLED
    start = time.perf_counter()
    for round_ in range(1, rounds + 1):
        relabelled = (extra[0], label(student.model, extra[0]))   # the same commands
        again, again_grid = train_surrogate(split, configs, seed=student_seed(seed, round_),
                                            device=device, progress=progress, workers=workers,
                                            extra=relabelled)
        distillation.round_val_losses.append(again.val_loss)
        if again.val_loss >= student.val_loss:
            break
        student, student_grid = again, again_grid
        distillation.rounds_kept = round_
    distillation.rounds_seconds = time.perf_counter() - start
    return student, student_grid, distillation


def train_inverse(
    split: SplitData, configs: Sequence[TrainConfig], *, seed: int = 0, device: str = 'cpu',
    progress: Progress | None = None, workers: int = 1,
) -> tuple[TrainResult[SurrogateMLP], list[TrainResult[SurrogateMLP]]]:
    """Grid-search the inverse baseline: calibrated blendshapes -> commands.

    The same MLP class with inputs and outputs swapped; it predicts (x~ + 1) / 2 in [0, 1] so
    that its hard-sigmoid output covers exactly the command range.
    """
    return grid_search(configs, MLPBuilder(52, split.x.shape[1]), split.inverse_rows(),
                       seed=seed, device=device, progress=progress, workers=workers)


def _refit_dead(result: TrainResult[SurrogateMLP],
                rows: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], seed: int,
                names: Sequence[str]) -> list[dict[str, Any]]:
    """Refit `result`'s dead outputs in place (`method.saturation`); their records, named."""
    records = refit_dead_outputs(result.model, rows, result.config, train_network, seed=seed)
    return [{'name': names[r.index], **r.as_metadata()} for r in records]


def surrogate_val_mae(model: nn.Module, split: SplitData, indices: np.ndarray) -> float:
    """Mean absolute error per blendshape of the surrogate on a subset (for the metadata)."""
    with torch.no_grad():
        pred = model(torch.as_tensor(split.x[split.val], dtype=torch.float32)).numpy()
    return float(np.abs(pred[:, indices] - split.y[split.val][:, indices]).mean())


def build_bundle(
    data: CollectionData,
    split: SplitData,
    surrogate: TrainResult[SurrogateMLP],
    surrogate_grid: list[TrainResult[SurrogateMLP]],
    inverse: TrainResult[SurrogateMLP] | None,
    solver: SolverSettings,
) -> ModelBundle:
    """Everything the model file carries: weights, provenance, solver defaults, NN index."""
    robot = data.robot
    train_idx = split.train
    extra: dict[str, dict[str, torch.Tensor]] = {
        # The nearest-neighbour start needs the training set: (normalised commands, targets).
        'train_set': {
            'x': torch.as_tensor(split.x[train_idx], dtype=torch.float32),
            'y': torch.as_tensor(split.y[train_idx], dtype=torch.float32),
        },
    }
    meta: dict[str, Any] = {
        'training': {
            # Who trained it, for the reports' provenance (benchmarks, evaluation).
            'trainer': f'{TRAINER} (torch {torch.__version__})',
            'sources': [str(Path(s).resolve()) for s in data.sources],
            'collection_seed': data.seed,
            'split_seed': split.seed,
            'split_sizes': [int(train_idx.size), int(split.val.size), int(split.test.size)],
            'loss': 'smooth_l1 (delta 1), mean over samples and blendshapes',
            'best': surrogate.summary(),
            'grid': [r.summary() for r in surrogate_grid],
            'val_mae': surrogate_val_mae(surrogate.model, split, robot.blendshape_indices),
        },
        'solver': dict(solver),
    }
    if inverse is not None:
        extra['inverse_nn'] = dict(inverse.model.state_dict())
        meta['inverse_nn'] = {'architecture': inverse.model.config, **inverse.summary()}
    return ModelBundle(surrogate.model, robot, data.robot_default, meta, extra)


def fit_model(
    data: CollectionData,
    configs: Sequence[TrainConfig],
    inverse_configs: Sequence[TrainConfig] = (),
    *,
    seed: int = 0,
    init_seed: int | None = None,
    device: str = 'cpu',
    solver: SolverSettings | None = None,
    progress: Progress | None = None,
    workers: int = 1,
    distil: int = 0,
    teachers: int = DEFAULT_TEACHERS,
    distil_rounds: int = DEFAULT_DISTIL_ROUNDS,
    split_ratios: tuple[float, float, float] = PAPER_SPLIT,
) -> ModelBundle:
    """Collection -> model bundle: split with `seed`, grid-search surrogate (and inverse
    baseline) from initial weights and batch order drawn with `init_seed` (default: `seed`, so
    that one seed names a model); `workers` processes train configurations in parallel.

    `distil` > 0: a second surrogate also learns from that many skin-safe random commands
    labelled by the mean of `teachers` additive teachers (`teach`, the grid's first
    configuration), for small collections; it replaces the first only where it validates
    better on the real samples. Up to `distil_rounds` born-again students follow, each
    learning the kept one's labels of the same commands, kept while validation falls.

    The kept surrogate's (and inverse network's) dead outputs, saturated on every real
    training sample while their targets vary, are refit on its frozen features
    (`method.saturation`); metadata['training']['dead_outputs'] records each one.

    `split_ratios` (train : validation : test, default the paper's 8:1:1): a model scored on
    another collection needs no test split of its own (`NO_TEST_SPLIT`).

    Two models on the same split with different `init_seed` show the training noise: how far
    apart two models trained on the *same* readings fall."""
    split = SplitData.from_collection(data, seed, split_ratios)
    weights_seed = seed if init_seed is None else init_seed
    if distil < 0:
        raise ValueError(f'distil must be >= 0 pseudo-samples, got {distil}')
    if teachers < 1:
        raise ValueError(f'need at least one teacher, got {teachers}')
    if distil_rounds < 0:
        raise ValueError(f'distil_rounds must be >= 0, got {distil_rounds}')
    best, grid = train_surrogate(split, configs, seed=weights_seed, device=device,
                                 progress=progress, workers=workers)
    distillation = None
    if distil:
        best, grid, distillation = _distilled(split, data.robot, configs, distil, best, grid,
                                              seed=weights_seed, device=device,
                                              progress=progress, workers=workers,
                                              teachers=teachers, rounds=distil_rounds)
    # on the real samples only: the check is of what the model predicts for the face
    dead = _refit_dead(best, split.rows(), weights_seed, ARKIT_NAMES)
    inverse, inverse_dead = None, []
    if inverse_configs:
        tagged = None if progress is None else (
            lambda label, *rest: progress(f'inverse {label}', *rest))
        inverse, _ = train_inverse(split, inverse_configs, seed=weights_seed, device=device,
                                   progress=tagged, workers=workers)
        inverse_dead = _refit_dead(inverse, split.inverse_rows(), weights_seed,
                                   data.robot.actuator_names)
    bundle = build_bundle(data, split, best, grid, inverse, solver or default_solver_settings())
    bundle.metadata['training']['dead_outputs'] = dead
    if inverse is not None:
        bundle.metadata['inverse_nn']['dead_outputs'] = inverse_dead
    bundle.metadata['training']['init_seed'] = weights_seed
    bundle.metadata['training']['split_ratios'] = [float(r) for r in split_ratios]
    if distillation is not None:
        bundle.metadata['training']['distillation'] = distillation.summary()
    return bundle


def choose_solver_lr(bundle: ModelBundle, data: CollectionData, split_seed: int) -> LrChoice:
    """The learning rate the model's solver records, chosen on its validation split by the
    surrogate distance of the commands it would send (solver.tuning); written into the
    bundle's metadata['solver'] and, with every candidate's d, metadata['training']. The
    validation targets only: the test split stays unseen, and no face is needed."""
    _, val, _ = model_split_indices(bundle.metadata['training'], len(data), split_seed)
    choice = choose_lr(Retargeter(bundle), data.targets[val])
    bundle.metadata['solver']['lr'] = choice.lr
    bundle.metadata['training']['solver_lr_choice'] = choice.as_metadata()
    return choice
