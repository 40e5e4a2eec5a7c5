"""The fast solver computes what the reference adam_solve computes (core/solver.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from face_retarget.method.model import SurrogateMLP
from face_retarget.method.solver.fast import (
    NUMBA_MAX_ROWS,
    SurrogateWeights,
    fast_adam_solve,
    solve_normalised_np,
)
from face_retarget.method.solver.objective import surrogate_distance
from face_retarget.method.solver.reference import adam_solve

KERNELS = ('numba', 'torch')


def make_problem(activation: str, rows: int, seed: int, hidden: int = 32, depth: int = 2,
                 actuators: int = 6):
    torch.manual_seed(seed)
    model = SurrogateMLP(actuators, 52, hidden=hidden, depth=depth, activation=activation).eval()
    rng = np.random.default_rng(seed)
    targets = torch.as_tensor(rng.uniform(0.0, 0.5, (rows, 52)), dtype=torch.float32)
    x0 = torch.as_tensor(rng.uniform(-0.5, 0.5, (rows, actuators)), dtype=torch.float32)
    mask = torch.ones(52)
    mask[[5, 17, 51]] = 0.0        # a robot judged on 49 shapes
    return model, targets, x0, mask


@pytest.mark.parametrize('kernel', KERNELS)
@pytest.mark.parametrize('projection', ('final', 'step'))
@pytest.mark.parametrize('activation', ('silu', 'relu', 'elu'))
def test_matches_reference_step_by_step(activation, projection, kernel):
    """Over a few steps, before sign flips can amplify rounding, the iterates agree tightly."""
    model, targets, x0, mask = make_problem(activation, rows=3, seed=1)
    for steps in (1, 3, 15):
        ref = adam_solve(model, targets, x0, steps=steps, lr=0.05, projection=projection,
                         blendshape_mask=mask)
        fast = fast_adam_solve(model, targets, x0, steps=steps, lr=0.05, projection=projection,
                               blendshape_mask=mask, kernel=kernel)
        assert fast.dtype == torch.float32 and fast.shape == ref.shape
        np.testing.assert_allclose(fast.numpy(), ref.numpy(), atol=2e-5, rtol=0)


@pytest.mark.parametrize('kernel', KERNELS)
@pytest.mark.parametrize('projection', ('final', 'step'))
@pytest.mark.parametrize('activation', ('silu', 'relu', 'elu'))
def test_same_final_surrogate_distance_after_200_steps(activation, projection, kernel):
    model, targets, x0, mask = make_problem(activation, rows=4, seed=2)
    ref = adam_solve(model, targets, x0, projection=projection, blendshape_mask=mask)
    fast = fast_adam_solve(model, targets, x0, projection=projection, blendshape_mask=mask,
                           kernel=kernel)
    assert fast.abs().max() <= 1.0
    d_ref = surrogate_distance(model, ref.numpy(), targets.numpy(), mask.numpy())
    d_fast = surrogate_distance(model, fast.numpy(), targets.numpy(), mask.numpy())
    np.testing.assert_allclose(d_fast, d_ref, rtol=1e-3, atol=1e-5)
    # the optimisation really moved: a solver that returned x0 would fail here
    d_start = surrogate_distance(model, x0.clamp(-1, 1).numpy(), targets.numpy(), mask.numpy())
    assert (d_ref < d_start - 1e-3).all()
    assert np.median(np.abs(fast.numpy() - ref.numpy())) < 1e-3


@pytest.mark.parametrize('rows', (1, 2, NUMBA_MAX_ROWS + 1, 300))
def test_batch_sizes_and_auto_kernel(rows):
    """Rows are independent problems: any batch (and the torch kernel's blocks of 256) agrees."""
    model, targets, x0, mask = make_problem('silu', rows=rows, seed=3)
    ref = adam_solve(model, targets, x0, steps=12, blendshape_mask=mask)
    fast = fast_adam_solve(model, targets, x0, steps=12, blendshape_mask=mask)
    np.testing.assert_allclose(fast.numpy(), ref.numpy(), atol=2e-5, rtol=0)
    one = fast_adam_solve(model, targets[-1:], x0[-1:], steps=12, blendshape_mask=mask)
    np.testing.assert_allclose(one.numpy(), fast[-1:].numpy(), atol=2e-6, rtol=0)


@pytest.mark.parametrize('kernel', KERNELS)
def test_full_size_surrogate_without_mask(kernel):
    """The default 4 x 256 network of 32 actuators, no mask (uniform 1/52 weights)."""
    model, targets, x0, _ = make_problem('silu', rows=2, seed=4, hidden=256, depth=4, actuators=32)
    ref = adam_solve(model, targets, x0, steps=20)
    fast = fast_adam_solve(model, targets, x0, steps=20, kernel=kernel)
    np.testing.assert_allclose(fast.numpy(), ref.numpy(), atol=5e-5, rtol=0)


def exact_net(output_bias: list[float]) -> SurrogateMLP:
    """ReLU net, no hidden layer, dyadic weights: at x = 0 every value is exact in float32,
    so a target can equal the prediction bit for bit, and logits can sit exactly on +-3."""
    model = SurrogateMLP(2, len(output_bias), hidden=4, depth=0, activation='relu').eval()
    with torch.no_grad():
        model.input.weight.copy_(torch.tensor([[1.0, 0.5], [0.5, -1.0], [-0.25, 1.0], [1.0, 1.0]]))
        model.input.bias.copy_(torch.tensor([1.0, 0.5, 0.25, 0.0]))   # last unit sits at a = 0
        model.output.weight.copy_(torch.full((len(output_bias), 4), 0.25))
        model.output.bias.copy_(torch.tensor(output_bias))
    return model


def one_step(model, targets, kernel):
    x0 = torch.zeros(1, 2)
    ref = adam_solve(model, targets, x0, steps=1, lr=0.1)
    fast = fast_adam_solve(model, targets, x0, steps=1, lr=0.1, kernel=kernel)
    return ref.numpy()[0], fast.numpy()[0]


@pytest.mark.parametrize('kernel', KERNELS)
def test_hardsigmoid_gradient_is_zero_outside_open_interval(kernel):
    # logits at x = 0: 0.25 * (1 + 0.5 + 0.25 + 0) + bias = 0.4375 + bias
    for bias, moves in ((3.0 - 0.4375, False),      # exactly +3: torch's gradient is 0
                        (-3.0 - 0.4375, False),     # exactly -3
                        (4.0, False), (-5.0, False),
                        (2.5 - 0.4375, True), (-2.5 - 0.4375, True)):
        model = exact_net([bias])
        targets = torch.full((1, 1), 0.3)
        ref, fast = one_step(model, targets, kernel)
        np.testing.assert_allclose(fast, ref, atol=1e-7)
        assert (np.abs(ref).max() > 0.05) == moves, (bias, ref)


@pytest.mark.parametrize('kernel', KERNELS)
def test_abs_gradient_is_zero_where_target_equals_prediction(kernel):
    model = exact_net([0.0, 0.5])
    with torch.no_grad():
        exact = model(torch.zeros(1, 2))
    ref, fast = one_step(model, exact, kernel)        # sign(0) = 0: nothing moves
    assert np.array_equal(ref, [0.0, 0.0]) and np.array_equal(fast, [0.0, 0.0])
    ref, fast = one_step(model, exact + torch.tensor([[0.0, 0.1]]), kernel)
    np.testing.assert_allclose(fast, ref, atol=1e-7)
    assert np.abs(ref).min() > 0.05
    # relu at a = 0 (the fourth unit) has zero gradient, as torch's threshold_backward
    with torch.no_grad():
        model.input.weight[:3] = 0.0                  # only the unit at a = 0 could pass x on
    ref, fast = one_step(model, exact + 0.1, kernel)
    assert np.array_equal(ref, [0.0, 0.0]) and np.array_equal(fast, [0.0, 0.0])


def test_weights_refresh_after_in_place_update():
    model, targets, x0, _mask = make_problem('elu', rows=1, seed=5)
    before = fast_adam_solve(model, targets, x0, steps=5, kernel='numba')
    with torch.no_grad():
        model.output.bias.add_(0.5)
    after = fast_adam_solve(model, targets, x0, steps=5, kernel='numba')
    ref = adam_solve(model, targets, x0, steps=5)
    assert not torch.allclose(before, after)
    np.testing.assert_allclose(after.numpy(), ref.numpy(), atol=2e-5)


def test_zero_steps_is_the_clamped_start():
    model, targets, x0, _ = make_problem('silu', rows=2, seed=6)
    x0 = x0 * 4
    for kernel in KERNELS:
        out = fast_adam_solve(model, targets, x0, steps=0, kernel=kernel)
        assert torch.equal(out, x0.clamp(-1, 1))


def test_bad_input_is_refused_with_a_clear_message():
    model, targets, x0, _mask = make_problem('silu', rows=2, seed=7)
    w = SurrogateWeights.from_module(model)
    with pytest.raises(ValueError, match='projection'):
        solve_normalised_np(w, targets.numpy(), x0.numpy(), projection='sometimes')
    with pytest.raises(ValueError, match='kernel'):
        solve_normalised_np(w, targets.numpy(), x0.numpy(), kernel='fortran')
    with pytest.raises(ValueError, match='x0 must have shape'):
        solve_normalised_np(w, targets.numpy(), x0.numpy()[:, :3])
    with pytest.raises(ValueError, match='blendshapes'):
        solve_normalised_np(w, targets.numpy()[:, :40], x0.numpy())
    bad = targets.numpy().copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        solve_normalised_np(w, bad, x0.numpy())
    with pytest.raises(ValueError, match='selects no blendshape'):
        solve_normalised_np(w, targets.numpy(), x0.numpy(), blendshape_mask=np.zeros(52))
    with pytest.raises(ValueError, match='steps'):
        solve_normalised_np(w, targets.numpy(), x0.numpy(), steps=-1)
    with pytest.raises(ValueError, match='CPU only'):
        solve_normalised_np(w, targets.numpy(), x0.numpy(), kernel='numba', device='cuda')
    with pytest.raises(TypeError, match='SurrogateMLP'):
        fast_adam_solve(torch.nn.Linear(6, 52), targets, x0)


@pytest.mark.process
def test_without_numba_the_torch_kernel_serves_every_batch():
    """A ROS install without numba still solves (torch kernel), and asking for numba says why."""
    import subprocess
    import sys

    code = '''
import sys
sys.modules['numba'] = None          # as if numba were not installed
import numpy as np, torch
from face_retarget.method.model import SurrogateMLP
from face_retarget.method.solver import fast as fast_solver
from face_retarget.method.solver.reference import adam_solve
assert not fast_solver.numba_available()
torch.manual_seed(0)
m = SurrogateMLP(4, 52, hidden=16, depth=1).eval()
t, x0 = torch.rand(1, 52) * 0.5, torch.zeros(1, 4)
fast = fast_solver.fast_adam_solve(m, t, x0, steps=5)
assert torch.allclose(fast, adam_solve(m, t, x0, steps=5), atol=2e-5)
try:
    fast_solver.fast_adam_solve(m, t, x0, steps=5, kernel='numba')
except RuntimeError as exc:
    assert 'numba is not installed' in str(exc), exc
else:
    raise AssertionError('no error')
print('ok')
'''
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith('ok')


def test_warm_up_compiles_the_kernel_for_a_node_start():
    from face_retarget.method.solver.fast import numba_available, warm_up

    warm_up()
    assert numba_available()          # numba is pinned in requirements.txt


def test_same_signature_as_adam_solve_so_it_can_replace_it():
    import inspect

    ref = inspect.signature(adam_solve).parameters
    fast = inspect.signature(fast_adam_solve).parameters
    for name, param in ref.items():
        assert name in fast, name
        assert (fast[name].kind, fast[name].default) == (param.kind, param.default), name
    extra = [p for n, p in fast.items() if n not in ref]
    assert all(p.default is not inspect.Parameter.empty for p in extra)


class HeldAt(torch.nn.Module):
    """Reference: the surrogate seeing x~ = -1 wherever keep is False (held at min)."""

    def __init__(self, surrogate, keep):
        super().__init__()
        self.surrogate, self.keep = surrogate, keep

    def forward(self, x):
        return self.surrogate(torch.where(self.keep, x, torch.full_like(x, -1.0)))


@pytest.mark.parametrize('kernel', KERNELS)
def test_held_actuators_match_adam_solve_on_a_wrapped_surrogate(kernel):
    model, targets, x0, mask = make_problem('silu', rows=5, seed=8)
    keep = torch.as_tensor(np.random.default_rng(8).random(x0.shape) < 0.6)
    start = torch.where(keep, x0, torch.full_like(x0, -1.0))
    ref = adam_solve(HeldAt(model, keep), targets, start, steps=15, blendshape_mask=mask)
    fast = fast_adam_solve(model, targets, start, steps=15, blendshape_mask=mask, kernel=kernel,
                           keep=keep)
    np.testing.assert_allclose(fast.numpy(), ref.numpy(), atol=2e-5, rtol=0)
    assert torch.equal(fast[~keep], start[~keep])       # held entries never move
    assert (fast[keep] != start[keep]).all()
    with pytest.raises(ValueError, match='keep must be a bool array'):
        fast_adam_solve(model, targets, start, keep=keep[:, :2], kernel=kernel)
