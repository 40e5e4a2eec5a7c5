"""The fast solver's torch kernel: Adam through the surrogate without autograd.

Tensor ops on blocks of rows with preallocated buffers (the throughput path, any torch device,
and the fallback when numba is not installed); see `solver.fast` for the maths.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray

from face_retarget.method.solver.weights import SurrogateWeights

BETA1, BETA2, EPS = 0.9, 0.999, 1e-8     # torch.optim.Adam defaults, as adam_solve uses them
BLOCK_ROWS = 256                          # rows per block, so activations stay in cache

_ATEN = torch.ops.aten


def _act_forward(kind: str, a: torch.Tensor, out: torch.Tensor) -> None:
    if kind == 'silu':
        _ATEN.silu.out(a, out=out)
    elif kind == 'relu':
        torch.clamp_min(a, 0.0, out=out)
    else:
        _ATEN.elu.out(a, 1.0, 1.0, 1.0, out=out)


def _act_backward(kind: str, grad: torch.Tensor, a: torch.Tensor, out: torch.Tensor) -> None:
    """The backward kernels autograd itself calls: zero relu gradient at 0, elu' = exp(a)."""
    if kind == 'silu':
        _ATEN.silu_backward.grad_input(grad, a, grad_input=out)
    elif kind == 'relu':
        _ATEN.threshold_backward.grad_input(grad, a, 0.0, grad_input=out)
    else:
        _ATEN.elu_backward.grad_input(grad, 1.0, 1.0, 1.0, False, a, grad_input=out)


class _TorchBlock:
    """Preallocated buffers for one block of rows; `run` does all steps on them in place.

    The forward and backward kernels autograd would call (silu / silu_backward, hardsigmoid /
    hardsigmoid_backward, addmm), called directly with out= buffers: no graph, no optimiser
    object, no allocation per step. Obeys torch.set_num_threads; runs on any torch device.
    """

    def __init__(self, w: SurrogateWeights, rows: int, device: torch.device) -> None:
        def t(a: NDArray[np.float32]) -> torch.Tensor:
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
        self.a = [buf(hidden) for _ in range(depth + 1)]     # pre-activations, for backward
        self.f, self.gh, self.ga = buf(hidden), buf(hidden), buf(hidden)
        self.z, self.y, self.gz = buf(n_out), buf(n_out), buf(n_out)
        self.gx, self.m, self.v, self.tc = buf(n_cmd), buf(n_cmd), buf(n_cmd), buf(n_cmd)
        self.xe = buf(n_cmd)

    def run(self, x: torch.Tensor, targets: torch.Tensor, weight: torch.Tensor, steps: int,
            neg_step: NDArray[np.float32], bc2_sqrt: NDArray[np.float32], step_projection: bool,
            keep: torch.Tensor | None = None) -> None:
        n = x.shape[0]
        kind = self.activation
        h = [b[:n] for b in self.h]
        a = [b[:n] for b in self.a]
        f, gh, ga, z, y, gz = (b[:n] for b in (self.f, self.gh, self.ga, self.z, self.y, self.gz))
        gx, m, v, tc = (b[:n] for b in (self.gx, self.m, self.v, self.tc))
        xe = x if keep is None else self.xe[:n]
        held_at = torch.full_like(xe, -1.0)
        m.zero_()
        v.zero_()
        depth = len(self.w_hidden)
        for k in range(steps):
            # forward (held actuators, keep False, are seen at -1 and get no gradient)
            if keep is not None:
                torch.where(keep, x, held_at, out=xe)
            torch.addmm(self.b_in, xe, self.w_in_t, out=a[0])
            _act_forward(kind, a[0], h[0])
            for layer in range(depth):
                torch.addmm(self.b_hidden[layer], h[layer], self.w_hidden_t[layer], out=a[layer + 1])
                _act_forward(kind, a[layer + 1], f)
                torch.add(h[layer], f, out=h[layer + 1])
            torch.addmm(self.b_out, h[depth], self.w_out_t, out=z)
            _ATEN.hardsigmoid.out(z, out=y)
            # backward: d/dy sum w |y - t| = w sign(y - t); hardsigmoid_backward adds the 1/6
            y.sub_(targets).sign_().mul_(weight)
            _ATEN.hardsigmoid_backward.grad_input(y, z, grad_input=gz)
            torch.mm(gz, self.w_out, out=gh)
            for layer in range(depth - 1, -1, -1):
                _act_backward(kind, gh, a[layer + 1], ga)
                gh.addmm_(ga, self.w_hidden[layer])
            _act_backward(kind, gh, a[0], ga)
            torch.mm(ga, self.w_in, out=gx)
            if keep is not None:
                gx.mul_(keep)
            # Adam (torch's single-tensor update)
            m.lerp_(gx, 1.0 - BETA1)
            v.mul_(BETA2).addcmul_(gx, gx, value=1.0 - BETA2)
            torch.sqrt(v, out=tc)
            tc.div_(float(bc2_sqrt[k])).add_(EPS)
            x.addcdiv_(m, tc, value=float(neg_step[k]))
            if step_projection:
                x.clamp_(-1.0, 1.0)


def solve_torch(w: SurrogateWeights, x: NDArray[np.float32], targets: NDArray[np.float32],
                weight: NDArray[np.float32], steps: int, neg_step: NDArray[np.float32],
                bc2_sqrt: NDArray[np.float32], step_projection: bool, device: str,
                keep: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
    """All steps for every row of x (N, C) float32, blocks of BLOCK_ROWS rows at a time."""
    dev = torch.device(device)
    xt = torch.from_numpy(x).to(dev)
    kt = None if keep is None else torch.from_numpy(keep).to(dev)
    tt = torch.from_numpy(targets).to(dev)
    wt = torch.from_numpy(weight).to(dev)
    block = _TorchBlock(w, min(BLOCK_ROWS, x.shape[0]), dev)
    for start in range(0, x.shape[0], BLOCK_ROWS):
        stop = min(start + BLOCK_ROWS, x.shape[0])
        block.run(xt[start:stop], tt[start:stop], wt, steps, neg_step, bc2_sqrt, step_projection,
                  None if kt is None else kt[start:stop])
    return xt.cpu().numpy()
