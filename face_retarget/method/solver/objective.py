"""The solver's objective (paper, eq. 7), in one place: per-blendshape loss weights, the
per-target surrogate distance, and the L1 nearest training target (the 'nearest' start and the
nearest-neighbour baseline)."""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

_F32 = np.float32


def loss_weights(num_blendshapes: int, blendshape_mask: ArrayLike | None) -> NDArray[np.float32]:
    """Per-blendshape weights mask / mask.sum(), float32 (uniform 1/B without a mask).

    With the robot's blendshape mask this makes the loss the mean absolute distance over the
    robot's blendshapes (eq. 7), ignoring the shapes it is not judged on.
    """
    if blendshape_mask is None:
        return np.full(num_blendshapes, 1.0 / num_blendshapes, dtype=_F32)
    mask = np.asarray(blendshape_mask, dtype=_F32).reshape(-1)
    if mask.shape[0] != num_blendshapes:
        raise ValueError(f'blendshape_mask has {mask.shape[0]} entries, targets have {num_blendshapes}')
    if not mask.sum() > 0:
        raise ValueError('blendshape_mask selects no blendshape')
    weights: NDArray[np.float32] = (mask / mask.sum()).astype(_F32)
    return weights


def surrogate_distance(
    surrogate: torch.nn.Module, x: ArrayLike, targets: ArrayLike,
    blendshape_mask: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Per-target objective (N,): weighted mean |surrogate(x) - target| (weights: loss_weights).

    `x` are normalised commands (N, C), `targets` calibrated blendshapes (N, B).
    """
    targets = np.atleast_2d(np.asarray(targets, dtype=_F32))
    weight = loss_weights(targets.shape[1], blendshape_mask)
    device = next(surrogate.parameters()).device
    with torch.no_grad():
        pred: torch.Tensor = surrogate(
            torch.as_tensor(np.atleast_2d(x), dtype=torch.float32, device=device))
    distance: NDArray[np.float32] = (np.abs(pred.cpu().numpy() - targets) * weight).sum(axis=1)
    return distance


def nearest_neighbour_index(
    reference: ArrayLike, queries: ArrayLike, indices: ArrayLike | None = None,
    chunk: int = 512,
) -> NDArray[np.int64]:
    """Index of each query's L1-nearest row of `reference` over the blendshapes `indices`."""
    ref = torch.as_tensor(np.asarray(reference, dtype=_F32))
    q = torch.as_tensor(np.asarray(queries, dtype=_F32))
    if indices is not None:
        sel = torch.as_tensor(np.asarray(indices, dtype=np.int64))
        ref, q = ref[:, sel], q[:, sel]
    out = [torch.cdist(q[k:k + chunk], ref, p=1).argmin(dim=1) for k in range(0, q.shape[0], chunk)]
    return torch.cat(out).numpy() if out else np.zeros(0, dtype=np.int64)
