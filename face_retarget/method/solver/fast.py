"""The reference Adam solve (`solver.reference.adam_solve`) without per-step framework overhead.

`adam_solve` spends almost all of its time in PyTorch's per-operation dispatch and autograd
bookkeeping: at batch 1 a 4x256 surrogate does ~0.6 M multiply-adds per step, a few
microseconds of arithmetic, but ~80 torch calls. Here the same computation is written out by
hand, once:

- forward:   a_0 = W_in x + b, h_0 = act(a_0); a_l = W_l h_{l-1} + b, h_l = h_{l-1} + act(a_l);
             z = W_out h_L + b, y = hardsigmoid(z) (the SurrogateMLP of method/model.py)
- backward:  only the gradient with respect to x (the weights are frozen), with torch's rules:
             d|u|/du = sign(u) (0 at 0), d hardsigmoid/dz = 1/6 on (-3, 3) and 0 elsewhere
             (also at +-3), relu' = [a > 0], elu' = exp(a) for a <= 0, silu' = s (1 + a (1 - s))
- Adam:      torch.optim.Adam's single-tensor update (lerp form of the first moment, bias
             corrections in double precision, then applied in float32)

Two kernels compute it: a compiled one (`solver.numba_kernel`, numba: one call runs all steps
of all rows, the latency path at small batch) and a torch one (`solver.torch_kernel`: tensor
ops without autograd on blocks of rows with preallocated buffers, the throughput path, any
device, and the fallback when numba is not installed). Both are float32 like the surrogate, so results equal
`adam_solve` up to float rounding (summation order differs between numba, MKL and autograd).

Blendshapes outside the mask have weight 0, so their rows of W_out contribute exactly nothing
to the gradient: they are dropped before solving.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from face_retarget.method.model import SurrogateMLP
from face_retarget.method.solver.objective import loss_weights
from face_retarget.method.solver.settings import DEFAULT_LR, DEFAULT_STEPS, FAST_KERNELS, PROJECTIONS
from face_retarget.method.solver.torch_kernel import BETA1, BETA2, solve_torch
from face_retarget.method.solver.weights import SurrogateWeights, surrogate_weights

try:  # the compiled kernel is optional: without numba the torch kernel does everything
    import numba
except ImportError:  # pragma: no cover - numba is in requirements.txt
    numba = None  # type: ignore[assignment]  # the optional-module idiom: None = not installed

ACTIVATION_CODES = {'silu': 0, 'relu': 1, 'elu': 2}
# Up to this many rows the compiled row-by-row kernel wins; above it BLAS matrix products do.
NUMBA_MAX_ROWS = 16

_F32 = np.float32


def adam_schedule(steps: int, lr: float) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Per-step -lr / (1 - b1^k) and sqrt(1 - b2^k), in double as torch computes them, then
    rounded to float32 as torch applies them to float32 tensors."""
    k = np.arange(1, steps + 1, dtype=np.float64)
    neg_step_size = -(lr / (1.0 - BETA1 ** k))
    bc2_sqrt = (1.0 - BETA2 ** k) ** 0.5
    return neg_step_size.astype(_F32), bc2_sqrt.astype(_F32)


_KERNEL_ERROR: list[str] = []


def _compiled_kernel() -> Callable[..., None] | None:
    """The numba row kernel (compiled at first use, then cached on disk by numba), or None
    where it cannot be had; the reason is kept for the error message."""
    if numba is None:
        _KERNEL_ERROR[:] = ['numba is not installed']
        return None
    try:
        from face_retarget.method.solver.numba_kernel import _solve_rows
    except (ImportError, RuntimeError, OSError) as exc:   # e.g. no writable cache location
        _KERNEL_ERROR[:] = [f'numba kernel unavailable: {exc}']
        return None
    return _solve_rows


def numba_available() -> bool:
    """Whether the compiled batch-1 kernel can be used in this process."""
    return _compiled_kernel() is not None


# ---- public API -----------------------------------------------------------------------------
def solve_normalised_np(
    weights: SurrogateWeights,
    targets: ArrayLike,
    x0: ArrayLike,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    projection: str = 'final',
    blendshape_mask: ArrayLike | None = None,
    kernel: str = 'auto',
    device: str = 'cpu',
    keep: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """adam_solve on numpy arrays: targets (N, B), x0 (N, C) -> normalised commands (N, C).

    `keep` (N, C) bool, optional: where False the actuator is held at its min, i.e. the
    surrogate sees x~ = -1 there and that entry is not optimised (adam_solve on a surrogate
    wrapped as `surrogate(torch.where(keep, x, -1))`, the solver's skin-aware phase).

    kernel 'numba' (compiled, row by row: fastest at small batch, CPU only), 'torch' (tensor
    ops without autograd on blocks of rows: large batches, any `device`) or 'auto' (numba up to
    NUMBA_MAX_ROWS rows on the CPU, else torch).
    """
    if projection not in PROJECTIONS:
        raise ValueError(f'projection must be one of {PROJECTIONS}, got {projection!r}')
    if kernel not in FAST_KERNELS:
        raise ValueError(f'kernel must be one of {FAST_KERNELS}, got {kernel!r}')
    if steps < 0:
        raise ValueError(f'steps must be non-negative, got {steps}')
    targets = np.ascontiguousarray(np.atleast_2d(targets), dtype=_F32)
    x = np.array(np.atleast_2d(x0), dtype=_F32, order='C', copy=True)
    n_out, n_cmd = weights.w_out.shape[0], weights.w_in.shape[1]
    if targets.shape[1] != n_out:
        raise ValueError(f'targets have {targets.shape[1]} blendshapes, the surrogate predicts {n_out}')
    if x.shape != (targets.shape[0], n_cmd):
        raise ValueError(f'x0 must have shape {(targets.shape[0], n_cmd)}, got {x.shape}')
    if not (np.isfinite(targets).all() and np.isfinite(x).all()):
        raise ValueError('targets or x0 contain NaN or inf')
    if keep is not None:
        keep = np.asarray(keep)
        if keep.shape != x.shape or keep.dtype != np.bool_:
            raise ValueError(f'keep must be a bool array of shape {x.shape}, got {keep.dtype} {keep.shape}')
        keep = np.ascontiguousarray(keep)
    weight = loss_weights(n_out, blendshape_mask)
    kept = np.flatnonzero(weight > 0)
    w = weights.masked(kept) if kept.size < n_out else weights
    # torch: grad of |.| * weight is weight * sign, then hardsigmoid multiplies by float32 1/6.
    w6 = (weight[kept] * _F32(1.0 / 6.0)).astype(_F32)
    tgt = np.ascontiguousarray(targets[:, kept])
    neg_step, bc2_sqrt = adam_schedule(steps, lr)
    on_cpu = torch.device(device).type == 'cpu'
    if kernel == 'auto':
        small = x.shape[0] <= NUMBA_MAX_ROWS
        kernel = 'numba' if on_cpu and small and numba_available() else 'torch'
    if kernel == 'numba':
        if not on_cpu:
            raise ValueError(f"kernel 'numba' runs on the CPU only, not on {device!r}")
        solve_rows = _compiled_kernel()
        if solve_rows is None:
            raise RuntimeError(f"kernel 'numba': {_KERNEL_ERROR[0]}; use kernel='torch'")
        rows_keep = np.ones(x.shape, dtype=np.bool_) if keep is None else keep
        solve_rows(x, rows_keep, tgt, w6, w.w_in, w.b_in, w.w_hidden, w.b_hidden, w.w_out, w.b_out,
                   neg_step, bc2_sqrt, int(steps), ACTIVATION_CODES[w.activation],
                   projection == 'step')
    else:
        x = solve_torch(w, x, tgt, weight[kept], steps, neg_step, bc2_sqrt, projection == 'step',
                         device, keep)
    return np.clip(x, -1.0, 1.0)


def fast_adam_solve(
    surrogate: torch.nn.Module,
    targets: torch.Tensor,
    x0: torch.Tensor,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    projection: str = 'final',
    blendshape_mask: torch.Tensor | None = None,
    kernel: str = 'auto',
    keep: torch.Tensor | None = None,
) -> torch.Tensor:
    """Drop-in for `solver.reference.adam_solve` (same arguments, same result up to float rounding).

    `keep` (N, C) bool holds actuators at their min where False (see solve_normalised_np).

    `surrogate` must be a SurrogateMLP (its weights are read, not called). Targets on a CUDA
    device are solved there with the torch kernel. Returns float32 (N, C) in [-1, 1] on x0's
    device.
    """
    weights = surrogate_weights(surrogate)
    mask = None if blendshape_mask is None else blendshape_mask.detach().cpu().numpy()
    x = solve_normalised_np(
        weights,
        targets.detach().cpu().numpy(),
        x0.detach().cpu().numpy(),
        steps=steps, lr=lr, projection=projection, blendshape_mask=mask, kernel=kernel,
        device=str(targets.device), keep=None if keep is None else keep.detach().cpu().numpy(),
    )
    return torch.from_numpy(x).to(x0.device)


def warm_up(steps: int = 2) -> None:
    """Compile (or load from numba's cache) the kernel now instead of at the first solve:
    call it when a node starts, so the first frame is not seconds late."""
    if not numba_available():
        return
    w = SurrogateWeights.from_module(SurrogateMLP(4, 4, hidden=8, depth=1))
    solve_normalised_np(w, np.zeros((1, 4)), np.zeros((1, 4)), steps=steps, kernel='numba')


__all__ = [
    'SurrogateWeights', 'adam_schedule', 'fast_adam_solve', 'numba_available', 'solve_normalised_np',
    'surrogate_weights', 'warm_up',
]
