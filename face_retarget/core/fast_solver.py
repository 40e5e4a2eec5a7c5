"""The reference Adam solve (core/solver.py `adam_solve`) without per-step framework overhead.

`adam_solve` spends almost all of its time in PyTorch's per-operation dispatch and autograd
bookkeeping: at batch 1 a 4x256 surrogate does ~0.6 M multiply-adds per step, a few
microseconds of arithmetic, but ~80 torch calls. Here the same computation is written out by
hand, once:

- forward:   a_0 = W_in x + b, h_0 = act(a_0); a_l = W_l h_{l-1} + b, h_l = h_{l-1} + act(a_l);
             z = W_out h_L + b, y = hardsigmoid(z) (the SurrogateMLP of core/model.py)
- backward:  only the gradient with respect to x (the weights are frozen), with torch's rules:
             d|u|/du = sign(u) (0 at 0), d hardsigmoid/dz = 1/6 on (-3, 3) and 0 elsewhere
             (also at +-3), relu' = [a > 0], elu' = exp(a) for a <= 0, silu' = s (1 + a (1 - s))
- Adam:      torch.optim.Adam's single-tensor update (lerp form of the first moment, bias
             corrections in double precision, then applied in float32)

Two kernels compute it: a compiled one (core/_fast_kernel.py, numba: one call runs all steps
of all rows, the latency path at small batch) and a torch one (tensor ops without autograd on
blocks of rows with preallocated buffers: the throughput path, any device, and the fallback
when numba is not installed). Both are float32 like the surrogate, so results equal
`adam_solve` up to float rounding (summation order differs between numba, MKL and autograd).

Blendshapes outside the mask have weight 0, so their rows of W_out contribute exactly nothing
to the gradient: they are dropped before solving.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch

from face_retarget.core.model import SurrogateMLP
from face_retarget.core.solver import DEFAULT_LR, DEFAULT_STEPS, PROJECTIONS

try:  # the compiled kernel is optional: without numba the torch kernel does everything
    import numba
except ImportError:  # pragma: no cover - numba is in requirements.txt
    numba = None

BETA1, BETA2, EPS = 0.9, 0.999, 1e-8     # torch.optim.Adam defaults, as adam_solve uses them
ACTIVATION_CODES = {'silu': 0, 'relu': 1, 'elu': 2}
KERNELS = ('auto', 'numba', 'torch')
# Up to this many rows the compiled row-by-row kernel wins; above it BLAS matrix products do.
NUMBA_MAX_ROWS = 16
BLOCK_ROWS = 256                 # torch kernel: rows per block, so activations stay in cache

_F32 = np.float32


@dataclass(frozen=True)
class SurrogateWeights:
    """A SurrogateMLP's parameters as contiguous float32 numpy arrays (torch layout: out x in)."""

    w_in: np.ndarray        # (H, C)
    b_in: np.ndarray        # (H,)
    w_hidden: np.ndarray    # (D, H, H)
    b_hidden: np.ndarray    # (D, H)
    w_out: np.ndarray       # (B, H)
    b_out: np.ndarray       # (B,)
    activation: str

    @classmethod
    def from_module(cls, surrogate: SurrogateMLP) -> SurrogateWeights:
        def arr(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=_F32)

        hidden = list(surrogate.hidden)
        width = surrogate.input.out_features
        return cls(
            w_in=arr(surrogate.input.weight),
            b_in=arr(surrogate.input.bias),
            w_hidden=(np.stack([arr(layer.weight) for layer in hidden]) if hidden
                      else np.zeros((0, width, width), _F32)),
            b_hidden=(np.stack([arr(layer.bias) for layer in hidden]) if hidden
                      else np.zeros((0, width), _F32)),
            w_out=arr(surrogate.output.weight),
            b_out=arr(surrogate.output.bias),
            activation=surrogate.config['activation'],
        )

    def masked(self, keep: np.ndarray) -> SurrogateWeights:
        """Only the output rows in `keep` (indices): the others carry zero loss weight."""
        return SurrogateWeights(
            self.w_in, self.b_in, self.w_hidden, self.b_hidden,
            np.ascontiguousarray(self.w_out[keep]), np.ascontiguousarray(self.b_out[keep]),
            self.activation,
        )


# Converted weights per module; refreshed when any parameter changes (torch bumps _version
# on every in-place update, e.g. an optimiser step) so a retrained surrogate is never stale.
_WEIGHT_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def surrogate_weights(surrogate: SurrogateMLP) -> SurrogateWeights:
    """Cached float32 numpy copy of a SurrogateMLP's parameters."""
    if not isinstance(surrogate, SurrogateMLP):
        raise TypeError(f'the fast solver needs a SurrogateMLP, got {type(surrogate).__name__}')
    stamp = tuple((id(p), p._version) for p in surrogate.parameters())
    cached = _WEIGHT_CACHE.get(surrogate)
    if cached is not None and cached[0] == stamp:
        return cached[1]
    weights = SurrogateWeights.from_module(surrogate)
    _WEIGHT_CACHE[surrogate] = (stamp, weights)
    return weights


def adam_schedule(steps: int, lr: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-step -lr / (1 - b1^k) and sqrt(1 - b2^k), in double as torch computes them, then
    rounded to float32 as torch applies them to float32 tensors."""
    k = np.arange(1, steps + 1, dtype=np.float64)
    neg_step_size = -(lr / (1.0 - BETA1 ** k))
    bc2_sqrt = (1.0 - BETA2 ** k) ** 0.5
    return neg_step_size.astype(_F32), bc2_sqrt.astype(_F32)


def loss_weights(num_blendshapes: int, blendshape_mask: np.ndarray | None) -> np.ndarray:
    """adam_solve's per-blendshape weights: mask / mask.sum() (uniform 1/B without a mask)."""
    if blendshape_mask is None:
        return np.full(num_blendshapes, 1.0 / num_blendshapes, dtype=_F32)
    mask = np.asarray(blendshape_mask, dtype=_F32).reshape(-1)
    if mask.shape[0] != num_blendshapes:
        raise ValueError(f'blendshape_mask has {mask.shape[0]} entries, targets have {num_blendshapes}')
    if not mask.sum() > 0:
        raise ValueError('blendshape_mask selects no blendshape')
    return (mask / mask.sum()).astype(_F32)


# ---- torch kernel (no autograd) -------------------------------------------------------------
class _TorchBlock:
    """Preallocated buffers for one block of rows; `run` does all steps on them in place.

    Plain tensor ops with out= / in-place: no autograd graph, no optimiser object, no
    allocation per step. Obeys torch.set_num_threads and runs on any torch device.
    """

    def __init__(self, w: SurrogateWeights, rows: int, device: torch.device) -> None:
        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a)).to(device)

        self.activation = w.activation
        self.w_in, self.b_in, self.w_out, self.b_out = t(w.w_in), t(w.b_in), t(w.w_out), t(w.b_out)
        self.w_hidden = [t(layer) for layer in w.w_hidden]
        self.b_hidden = [t(b) for b in w.b_hidden]
        # Transposed copies so every forward product is a plain row-major GEMM.
        self.w_in_t = self.w_in.t().contiguous()
        self.w_hidden_t = [layer.t().contiguous() for layer in self.w_hidden]
        self.w_out_t = self.w_out.t().contiguous()
        hidden, n_cmd, n_out = w.w_in.shape[0], w.w_in.shape[1], w.w_out.shape[0]
        depth = len(self.w_hidden)

        def buf(cols: int) -> torch.Tensor:
            return torch.empty((rows, cols), dtype=torch.float32, device=device)

        self.h = [buf(hidden) for _ in range(depth + 1)]     # h_0 .. h_D
        self.d = [buf(hidden) for _ in range(depth + 1)]     # act'(a_l)
        self.a, self.t1, self.t2, self.gh = buf(hidden), buf(hidden), buf(hidden), buf(hidden)
        self.z, self.y = buf(n_out), buf(n_out)
        self.zmask = torch.empty((rows, n_out), dtype=torch.bool, device=device)
        self.gx, self.m, self.v, self.tc = buf(n_cmd), buf(n_cmd), buf(n_cmd), buf(n_cmd)

    def _act(self, n: int, a: torch.Tensor, f: torch.Tensor, d: torch.Tensor) -> None:
        """f = act(a) and d = act'(a), the derivative written as torch's backward computes it."""
        t1, t2 = self.t1[:n], self.t2[:n]
        if self.activation == 'silu':
            torch.neg(a, out=t1)
            t1.exp_().add_(1.0)
            torch.div(a, t1, out=f)              # silu = a / (1 + exp(-a)), torch's forward
            t1.reciprocal_()                     # s = sigmoid(a)
            torch.sub(t1, 1.0, out=t2).neg_()  # 1 - s
            t2.mul_(a).add_(1.0)
            torch.mul(t1, t2, out=d)             # s (1 + a (1 - s))
        elif self.activation == 'relu':
            torch.clamp_min(a, 0.0, out=f)
            torch.sign(f, out=d)                 # [a > 0]: zero gradient at a = 0, as torch
        else:  # elu, alpha = 1
            torch.clamp_max(a, 0.0, out=t1)
            torch.exp(t1, out=d)                 # exp(min(a, 0)): exp(a) below 0, 1 above
            t1.expm1_()
            torch.clamp_min(a, 0.0, out=f)
            f.add_(t1)                           # a above 0, exp(a) - 1 below

    def run(self, x: torch.Tensor, targets: torch.Tensor, w6: torch.Tensor, steps: int,
            neg_step: np.ndarray, bc2_sqrt: np.ndarray, step_projection: bool) -> None:
        n = x.shape[0]
        h = [b[:n] for b in self.h]
        d = [b[:n] for b in self.d]
        a, gh, z, y, zmask = self.a[:n], self.gh[:n], self.z[:n], self.y[:n], self.zmask[:n]
        gx, m, v, tc = self.gx[:n], self.m[:n], self.v[:n], self.tc[:n]
        m.zero_()
        v.zero_()
        depth = len(self.w_hidden)
        for k in range(steps):
            # forward
            torch.addmm(self.b_in, x, self.w_in_t, out=a)
            self._act(n, a, h[0], d[0])
            for layer in range(depth):
                torch.addmm(self.b_hidden[layer], h[layer], self.w_hidden_t[layer], out=a)
                self._act(n, a, gh, d[layer + 1])  # gh is free in the forward pass
                torch.add(h[layer], gh, out=h[layer + 1])
            torch.addmm(self.b_out, h[depth], self.w_out_t, out=z)
            torch.add(z, 3.0, out=y)
            y.clamp_(0.0, 6.0).div_(6.0)
            # backward: dL/dz = sign(y - t) * w / 6 inside (-3, 3), 0 outside
            y.sub_(targets).sign_().mul_(w6)
            torch.lt(z.abs_(), 3.0, out=zmask)
            y.mul_(zmask)
            torch.mm(y, self.w_out, out=gh)
            for layer in range(depth - 1, -1, -1):
                torch.mul(gh, d[layer + 1], out=a)
                gh.addmm_(a, self.w_hidden[layer])
            gh.mul_(d[0])
            torch.mm(gh, self.w_in, out=gx)
            # Adam (torch's single-tensor update)
            m.lerp_(gx, 1.0 - BETA1)
            v.mul_(BETA2).addcmul_(gx, gx, value=1.0 - BETA2)
            torch.sqrt(v, out=tc)
            tc.div_(float(bc2_sqrt[k])).add_(EPS)
            x.addcdiv_(m, tc, value=float(neg_step[k]))
            if step_projection:
                x.clamp_(-1.0, 1.0)


def _solve_torch(w, x, targets, w6, steps, neg_step, bc2_sqrt, step_projection, device) -> np.ndarray:
    dev = torch.device(device)
    xt = torch.from_numpy(x).to(dev)
    tt = torch.from_numpy(targets).to(dev)
    w6t = torch.from_numpy(w6).to(dev)
    block = _TorchBlock(w, min(BLOCK_ROWS, x.shape[0]), dev)
    for start in range(0, x.shape[0], BLOCK_ROWS):
        stop = min(start + BLOCK_ROWS, x.shape[0])
        block.run(xt[start:stop], tt[start:stop], w6t, steps, neg_step, bc2_sqrt, step_projection)
    return xt.cpu().numpy()


# ---- compiled kernel ------------------------------------------------------------------------

def _compiled_kernel():
    """The numba row kernel (compiled at first use, then cached on disk by numba)."""
    if numba is None:
        raise RuntimeError('the numba kernel needs numba, which is not installed')
    from face_retarget.core._fast_kernel import _solve_rows

    return _solve_rows


def numba_available() -> bool:
    return numba is not None


# ---- public API -----------------------------------------------------------------------------
def solve_normalised_np(
    weights: SurrogateWeights,
    targets: np.ndarray,
    x0: np.ndarray,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    projection: str = 'final',
    blendshape_mask: np.ndarray | None = None,
    kernel: str = 'auto',
    device: str = 'cpu',
) -> np.ndarray:
    """adam_solve on numpy arrays: targets (N, B), x0 (N, C) -> normalised commands (N, C).

    kernel 'numba' (compiled, row by row: fastest at small batch, CPU only), 'torch' (tensor
    ops without autograd on blocks of rows: large batches, any `device`) or 'auto' (numba up to
    NUMBA_MAX_ROWS rows on the CPU, else torch).
    """
    if projection not in PROJECTIONS:
        raise ValueError(f'projection must be one of {PROJECTIONS}, got {projection!r}')
    if kernel not in KERNELS:
        raise ValueError(f'kernel must be one of {KERNELS}, got {kernel!r}')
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
    weight = loss_weights(n_out, blendshape_mask)
    keep = np.flatnonzero(weight > 0)
    w = weights.masked(keep) if keep.size < n_out else weights
    # torch: grad of |.| * weight is weight * sign, then hardsigmoid multiplies by float32 1/6.
    w6 = (weight[keep] * _F32(1.0 / 6.0)).astype(_F32)
    tgt = np.ascontiguousarray(targets[:, keep])
    neg_step, bc2_sqrt = adam_schedule(steps, lr)
    on_cpu = torch.device(device).type == 'cpu'
    if kernel == 'auto':
        small = x.shape[0] <= NUMBA_MAX_ROWS
        kernel = 'numba' if numba is not None and on_cpu and small else 'torch'
    if kernel == 'numba':
        if not on_cpu:
            raise ValueError(f"kernel 'numba' runs on the CPU only, not on {device!r}")
        solve_rows = _compiled_kernel()
        solve_rows(x, tgt, w6, w.w_in, w.b_in, w.w_hidden, w.b_hidden, w.w_out, w.b_out,
                   neg_step, bc2_sqrt, int(steps), ACTIVATION_CODES[w.activation],
                   projection == 'step')
    else:
        x = _solve_torch(w, x, tgt, w6, steps, neg_step, bc2_sqrt, projection == 'step', device)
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
) -> torch.Tensor:
    """Drop-in for `core.solver.adam_solve` (same arguments, same result up to float rounding).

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
        device=str(targets.device),
    )
    return torch.from_numpy(x).to(x0.device)


def surrogate_distance(
    surrogate: torch.nn.Module, targets: np.ndarray, x: np.ndarray,
    blendshape_mask: np.ndarray | None = None,
) -> np.ndarray:
    """Per-target objective of adam_solve: weighted mean |surrogate(x) - target| (N,)."""
    targets = np.atleast_2d(np.asarray(targets, dtype=_F32))
    weight = loss_weights(targets.shape[1], blendshape_mask)
    with torch.no_grad():
        pred = surrogate(torch.as_tensor(np.atleast_2d(x), dtype=torch.float32)).numpy()
    return (np.abs(pred - targets) * weight).sum(axis=1)


def warm_up(steps: int = 2) -> None:
    """Compile the numba kernel now (a few seconds) instead of at the first solve."""
    if numba is None:
        return
    w = SurrogateWeights.from_module(SurrogateMLP(4, 4, hidden=8, depth=1))
    solve_normalised_np(w, np.zeros((1, 4)), np.zeros((1, 4)), steps=steps, kernel='numba')


__all__ = [
    'SurrogateWeights', 'adam_schedule', 'fast_adam_solve', 'loss_weights', 'numba_available',
    'solve_normalised_np', 'surrogate_distance', 'surrogate_weights', 'warm_up',
]
