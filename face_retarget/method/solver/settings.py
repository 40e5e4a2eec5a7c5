"""The solver's settings and their defaults, in one place for every solver module.

The paper (III-C) optimises from the rest pose for 200 steps with Adam and clips only at the
end. The defaults here were chosen by measurement instead (`face-retarget evaluate
--compare-solvers`, EVALUATION.md): on faces with dead zones near rest a rest start sits where
the surrogate's gradient is ~0; mid-range starts past every dead zone but is the rest pose of
a bidirectional actuator, so the default tries rest, mid-range and the nearest training sample
(one batch) and keeps the best. Per-step projection and the skin-aware second phase
(skin_refine) both lowered closed-loop BD.
"""

from __future__ import annotations

from typing import TypedDict

DEFAULT_STEPS = 200
DEFAULT_LR = 0.05
PROJECTIONS = ('final', 'step')
INIT_STRATEGIES = ('rest', 'mid', 'nearest', 'multi')
# 'numba' (compiled, row by row), 'torch' (tensor ops without autograd, blocks of rows) and
# 'auto' (numba for small batches on the CPU, else torch) are the fast solver's kernels;
# 'reference' is the plain torch.optim.Adam loop (`adam_solve`), the yardstick they must match.
KERNELS = ('auto', 'numba', 'torch', 'reference')
FAST_KERNELS = KERNELS[:3]

DEFAULT_INIT = 'multi'
DEFAULT_PROJECTION = 'step'
DEFAULT_SKIN_REFINE = 0.5



class SolverSettings(TypedDict):
    """A model file's metadata['solver']: the defaults its Retargeter solves with."""

    init: str
    lr: float
    steps: int
    projection: str
    skin_refine: float


# What a model file without recorded settings is solved with: the paper's recipe.
PAPER_SETTINGS: SolverSettings = {
    'init': 'rest', 'lr': DEFAULT_LR, 'steps': DEFAULT_STEPS, 'projection': 'final',
    'skin_refine': 0.0,
}


def default_solver_settings() -> SolverSettings:
    """What a new model file records in metadata['solver'] unless told otherwise."""
    return {'init': DEFAULT_INIT, 'lr': DEFAULT_LR, 'steps': DEFAULT_STEPS,
            'projection': DEFAULT_PROJECTION, 'skin_refine': DEFAULT_SKIN_REFINE}
