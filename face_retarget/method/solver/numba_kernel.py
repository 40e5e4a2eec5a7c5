"""The compiled row kernel of `solver.fast` (imported only when numba is installed).

One call runs every Adam step for every row, so Python is entered once per solve. Everything
is float32 like the surrogate; `reassoc` lets LLVM vectorise the dot products, `contract`
allows fused multiply-add: results differ from torch's only by summation order. The compiled
code is cached on disk (numba's cache) so a new process does not recompile.
"""

import numba
import numpy as np
from numpy.typing import NDArray

# numba compiles from the argument types at the first call; the annotations are for readers
# and mypy only.
F32 = NDArray[np.float32]
_jit = numba.njit(fastmath={'reassoc', 'contract', 'nsz'}, nogil=True, cache=True)


@_jit
def _solve_rows(x: F32, keep: NDArray[np.bool_], targets: F32, w6: F32, w_in: F32, b_in: F32,
                w_hid: F32, b_hid: F32, w_out: F32, b_out: F32, neg_step: F32, bc2_sqrt: F32,
                steps: int, act: int, step_projection: bool) -> None:
    """All steps for every row, in place on x (N, C); float32 throughout.

    keep (N, C) bool: where False the surrogate sees -1 (actuator held at its min) and that
    entry gets no gradient, as torch.where(keep, x, -1) would give it.
    """
    n_rows, n_cmd = x.shape
    hidden = w_in.shape[0]
    depth = w_hid.shape[0]
    n_out = w_out.shape[0]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    three = np.float32(3.0)
    sixth_of = np.float32(6.0)
    b1c = np.float32(1.0 - 0.9)
    b2 = np.float32(0.999)
    b2c = np.float32(1.0 - 0.999)
    eps = np.float32(1e-8)
    h = np.empty((depth + 1, hidden), np.float32)
    d = np.empty((depth + 1, hidden), np.float32)
    a = np.empty(hidden, np.float32)
    gh = np.empty(hidden, np.float32)
    ga = np.empty(hidden, np.float32)
    gz = np.empty(n_out, np.float32)
    gx = np.empty(n_cmd, np.float32)
    m = np.empty(n_cmd, np.float32)
    v = np.empty(n_cmd, np.float32)
    xe = np.empty(n_cmd, np.float32)
    for r in range(n_rows):
        xr = x[r]
        kr = keep[r]
        tr = targets[r]
        m[:] = zero
        v[:] = zero
        for k in range(steps):
            # ---- forward
            for j in range(n_cmd):
                xe[j] = xr[j] if kr[j] else -one
            _matvec(w_in, xe, b_in, a)
            _activate(a, h[0], d[0], act)
            for layer in range(depth):
                _matvec(w_hid[layer], h[layer], b_hid[layer], a)
                _activate(a, ga, d[layer + 1], act)
                for i in range(hidden):
                    h[layer + 1, i] = h[layer, i] + ga[i]
            _matvec(w_out, h[depth], b_out, gz)
            # ---- backward (gz holds z first)
            for o in range(n_out):
                z = gz[o]
                if z > -three and z < three:
                    y = min(max(z + three, zero), sixth_of) / sixth_of
                    diff = y - tr[o]
                    s = one if diff > zero else (-one if diff < zero else zero)
                    gz[o] = s * w6[o]
                else:
                    gz[o] = zero
            _matvec_t(w_out, gz, gh)
            for layer in range(depth - 1, -1, -1):
                for i in range(hidden):
                    ga[i] = gh[i] * d[layer + 1, i]
                _matvec_t_add(w_hid[layer], ga, gh)
            for i in range(hidden):
                ga[i] = gh[i] * d[0, i]
            _matvec_t(w_in, ga, gx)
            for j in range(n_cmd):
                if not kr[j]:
                    gx[j] = zero
            # ---- Adam
            ns = neg_step[k]
            bc = bc2_sqrt[k]
            for j in range(n_cmd):
                g = gx[j]
                m[j] = m[j] + b1c * (g - m[j])
                v[j] = v[j] * b2 + b2c * g * g
                denom = np.sqrt(v[j]) / bc + eps
                xj = xr[j] + ns * (m[j] / denom)
                if step_projection:
                    xj = min(max(xj, -one), one)
                xr[j] = xj


@_jit
def _activate(a: F32, f: F32, d: F32, act: int) -> None:
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for i in range(a.shape[0]):
        ai = a[i]
        if act == 0:
            e = one + np.exp(-ai)
            f[i] = ai / e
            s = one / e
            d[i] = s * (one + ai * (one - s))
        elif act == 1:
            if ai > zero:
                f[i] = ai
                d[i] = one
            else:
                f[i] = zero
                d[i] = zero
        else:
            if ai > zero:
                f[i] = ai
                d[i] = one
            else:
                f[i] = np.expm1(ai)
                d[i] = np.exp(ai)


@_jit
def _matvec(w: F32, v: F32, b: F32, out: F32) -> None:
    """out = w @ v + b, four rows at a time so each load of v feeds four accumulators."""
    rows, cols = w.shape
    o = 0
    while o + 4 <= rows:
        a0 = np.float32(0.0)
        a1 = np.float32(0.0)
        a2 = np.float32(0.0)
        a3 = np.float32(0.0)
        for i in range(cols):
            vi = v[i]
            a0 += w[o, i] * vi
            a1 += w[o + 1, i] * vi
            a2 += w[o + 2, i] * vi
            a3 += w[o + 3, i] * vi
        out[o] = a0 + b[o]
        out[o + 1] = a1 + b[o + 1]
        out[o + 2] = a2 + b[o + 2]
        out[o + 3] = a3 + b[o + 3]
        o += 4
    while o < rows:
        acc = np.float32(0.0)
        for i in range(cols):
            acc += w[o, i] * v[i]
        out[o] = acc + b[o]
        o += 1


@_jit
def _matvec_t(w: F32, g: F32, out: F32) -> None:
    """out = w.T @ g."""
    for i in range(out.shape[0]):
        out[i] = np.float32(0.0)
    _matvec_t_add(w, g, out)


@_jit
def _matvec_t_add(w: F32, g: F32, out: F32) -> None:
    """out += w.T @ g, streaming four rows of w per pass over out."""
    rows, cols = w.shape
    o = 0
    while o + 4 <= rows:
        g0 = g[o]
        g1 = g[o + 1]
        g2 = g[o + 2]
        g3 = g[o + 3]
        for i in range(cols):
            out[i] += g0 * w[o, i] + g1 * w[o + 1, i] + g2 * w[o + 2, i] + g3 * w[o + 3, i]
        o += 4
    while o < rows:
        go = g[o]
        for i in range(cols):
            out[i] += go * w[o, i]
        o += 1
