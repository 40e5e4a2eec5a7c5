"""Training the amortized network (`method.amortized`) through the frozen surrogate.

The paper (V-A) warns that a network trained to map blendshapes to the *collected* commands
cannot work: many commands are unpredictable from the face they make (invisible actuators,
dead zones, several commands for one face). This inverse network never sees a command. It is
trained *through the frozen surrogate*: for a target t it proposes x = net(t) and is penalised
by the solver's own objective, the weighted mean |surrogate(x) - t| over the robot's
blendshapes. Any command that makes the right face is equally good, so nothing unpredictable
has to be predicted; the network learns what 200 Adam steps would find, in one pass.

Training targets: the calibrated readings of the surrogate's training split (faces the robot
can make) plus synthetic human-like targets drawn fresh every step (`human_like_targets`):
blends of training faces, partial faces, and sparse, mostly left/right-symmetric activations
of a few shapes, which is what calibrated human frames look like (most shapes near zero, a few
active, symmetric). The recorded human takes in shared/data/human-arkit are *not* used: they
are the evaluation set for human retargeting, and training on them would flatter the result.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from face_retarget.data.dataset import CollectionData, model_split_indices
from face_retarget.face import arkit
from face_retarget.method.amortized import (
    AmortizedTraining,
    InverseMLP,
    attach_amortized,
    skin_constraint_normalised,
)
from face_retarget.method.model import ModelBundle
from face_retarget.method.solver.objective import loss_weights


def blendshape_weights(bundle: ModelBundle) -> np.ndarray:
    """The solver's per-shape loss weights: 1/|S| on the robot's blendshapes S, 0 elsewhere."""
    return loss_weights(arkit.NUM_BLENDSHAPES, bundle.robot.blendshape_mask)


_MIRROR = np.array([
    arkit.blendshape_index(name.replace('Left', 'Right')) if 'Left' in name
    else arkit.blendshape_index(name.replace('Right', 'Left')) if 'Right' in name
    else i
    for i, name in enumerate(arkit.ARKIT_NAMES)
])


def human_like_targets(
    train_targets: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """n synthetic calibrated targets (n, 52) in [0, 1], shaped like human frames.

    A third each: convex blends of 2-3 training faces at a random intensity; training faces
    with a random part of their shapes switched off; 1-6 active shapes (values skewed small),
    mirrored to the other side with small asymmetry 70% of the time, like real faces.
    """
    train_targets = np.asarray(train_targets, dtype=np.float64)
    if train_targets.ndim != 2 or train_targets.shape[1] != arkit.NUM_BLENDSHAPES or not len(train_targets):
        raise ValueError(f'train_targets must be (N, 52) with N >= 1, got {train_targets.shape}')
    n_blend, n_part = n // 3, n // 3
    n_sparse = n - n_blend - n_part
    k = train_targets.shape[0]
    picks = train_targets[rng.integers(0, k, size=(n_blend, 3))]            # (n, 3, 52)
    weights = rng.dirichlet(np.ones(3), size=n_blend)
    weights[rng.random(n_blend) < 0.5, 2] = 0.0                            # half of them: 2 faces
    weights /= weights.sum(axis=1, keepdims=True)
    blends = np.einsum('nk,nkb->nb', weights, picks) * rng.uniform(0.6, 1.4, (n_blend, 1))
    partial = train_targets[rng.integers(0, k, size=n_part)]
    partial = partial * (rng.random((n_part, arkit.NUM_BLENDSHAPES)) < rng.uniform(0.3, 0.8, (n_part, 1)))
    sparse = np.zeros((n_sparse, arkit.NUM_BLENDSHAPES))
    count = rng.integers(1, 7, size=n_sparse)
    for row in range(n_sparse):
        shapes = rng.choice(arkit.NUM_BLENDSHAPES, size=count[row], replace=False)
        sparse[row, shapes] = rng.uniform(0.0, 1.0, count[row]) ** 1.5
        if rng.random() < 0.7:
            mirrored = sparse[row, shapes] * rng.uniform(0.8, 1.2, count[row])
            sparse[row, _MIRROR[shapes]] = np.maximum(sparse[row, _MIRROR[shapes]], mirrored)
    out = np.concatenate([blends, partial, sparse])
    shuffled: NDArray[np.float64] = np.clip(out, 0.0, 1.0)[rng.permutation(n)]
    return shuffled


def _surrogate_distance(surrogate: nn.Module, net: nn.Module, targets: torch.Tensor,
                        weight: torch.Tensor,
                        pairs: tuple[tuple[int, int], ...] = ()) -> torch.Tensor:
    """Per-target solver objective of the network's commands after the skin constraint (N,).

    The constraint is inside the objective because it is applied to every command sent: a
    network trained without it learns to use both sides of a pair, and the constraint then
    changes the face it found.
    """
    x = skin_constraint_normalised(net(targets), pairs)
    prediction: torch.Tensor = surrogate(x)
    return ((prediction - targets).abs() * weight).sum(dim=1)


def train_amortized(
    bundle: ModelBundle,
    train_targets: np.ndarray,
    *,
    val_targets: np.ndarray | None = None,
    steps: int = 3000,
    batch: int = 256,
    lr: float = 2e-3,
    hidden: int = 256,
    depth: int = 3,
    activation: str = 'silu',
    synthetic_fraction: float = 0.5,
    seed: int = 0,
    eval_every: int = 250,
    progress: Callable[[int, float], None] | None = None,
) -> AmortizedTraining:
    """Train the inverse network through the bundle's frozen surrogate.

    Each step draws `batch` targets: (1 - synthetic_fraction) from `train_targets` (calibrated
    readings of the surrogate's training split) and the rest fresh from `human_like_targets`.
    Adam with a cosine learning-rate decay; with `val_targets`, the weights with the lowest
    validation distance are kept. `progress(step, loss)` is called every `eval_every` steps.
    """
    train_targets = np.asarray(train_targets, dtype=np.float64)
    if train_targets.ndim != 2 or train_targets.shape[1] != arkit.NUM_BLENDSHAPES:
        raise ValueError(f'train_targets must have shape (N, 52), got {train_targets.shape}')
    if train_targets.shape[0] < 1:
        raise ValueError('train_targets is empty')
    if not np.isfinite(train_targets).all():
        raise ValueError('train_targets contain NaN or inf')
    if steps < 1 or batch < 1:
        raise ValueError(f'steps and batch must be at least 1, got {steps} and {batch}')
    if not 0.0 <= synthetic_fraction <= 1.0:
        raise ValueError(f'synthetic_fraction must lie in [0, 1], got {synthetic_fraction}')
    train_targets = np.clip(train_targets, 0.0, 1.0)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    surrogate = bundle.surrogate
    device = next(surrogate.parameters()).device
    net = InverseMLP(bundle.robot.num_actuators, hidden=hidden, depth=depth,
                     activation=activation).to(device)
    weight = torch.as_tensor(blendshape_weights(bundle), device=device)
    pairs = bundle.robot.antagonistic_pairs
    val = None if val_targets is None else torch.as_tensor(
        np.clip(np.asarray(val_targets, dtype=np.float32), 0, 1), device=device)
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda k: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(k, steps) / steps)))
    n_syn = round(batch * synthetic_fraction)
    frozen = [p.requires_grad for p in surrogate.parameters()]
    was_training = surrogate.training
    surrogate.eval()
    for p in surrogate.parameters():
        p.requires_grad_(False)            # frozen: only the inverse network learns
    best_val, best_state, history = math.inf, None, []
    try:
        for step in range(1, steps + 1):
            rows = train_targets[rng.integers(0, train_targets.shape[0], size=batch - n_syn)]
            if n_syn:
                rows = np.concatenate([rows, human_like_targets(train_targets, n_syn, rng)])
            t = torch.as_tensor(rows, dtype=torch.float32, device=device)
            loss = _surrogate_distance(surrogate, net, t, weight, pairs).mean()
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            schedule.step()
            if step % eval_every == 0 or step == steps:
                entry = {'step': step, 'train_distance': float(loss.detach())}
                if val is not None:
                    net.eval()
                    with torch.no_grad():
                        entry['val_distance'] = float(
                            _surrogate_distance(surrogate, net, val, weight, pairs).mean())
                    net.train()
                    if entry['val_distance'] < best_val:
                        best_val = entry['val_distance']
                        best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
                history.append(entry)
                if progress:
                    progress(step, entry['train_distance'])
    finally:
        for p, flag in zip(surrogate.parameters(), frozen):
            p.requires_grad_(flag)
        surrogate.train(was_training)
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    info = {
        'steps': steps, 'batch': batch, 'lr': lr, 'seed': seed,
        'synthetic_fraction': synthetic_fraction,
        'train_targets': int(train_targets.shape[0]),
        'objective': 'weighted mean |surrogate(skin(net(t))) - t| over the robot blendshapes',
        'history': history,
    }
    if val is not None:
        info['best_val_distance'] = best_val
    return AmortizedTraining(net, info)


def surrogate_split(bundle: ModelBundle, n: int, split_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Training and validation indices of the surrogate's own split of an n-sample collection
    (its recorded ratios): another split would put the surrogate's validation or test targets
    into the network's training set."""
    train, val, _ = model_split_indices(bundle.metadata.get('training') or {}, n, split_seed)
    return train, val


def amortize_collection(
    bundle: ModelBundle, data: CollectionData, split_seed: int, **train_kwargs: Any
) -> AmortizedTraining:
    """Train the network on a collection's training split (validated on its validation split)
    and attach it to the bundle; the collection must be of the bundle's robot."""
    if data.robot.fingerprint() != bundle.robot.fingerprint():
        raise ValueError(
            f'{data.sources[0]}: collected on robot {data.robot.name!r} '
            f'({data.robot.fingerprint()}), the model is for {bundle.robot.name!r} '
            f'({bundle.robot.fingerprint()})'
        )
    train, val = surrogate_split(bundle, len(data), split_seed)
    targets = data.targets
    result = train_amortized(bundle, targets[train], val_targets=targets[val], **train_kwargs)
    result.info['bags'] = [str(p) for p in data.sources]
    result.info['split_seed'] = split_seed
    attach_amortized(bundle, result)
    return result
