"""Command optimisation through the surrogate (paper, III-C, eqs. 6-8), one package.

- `settings`: the solver's options and defaults (start, projection, steps, lr, kernels);
- `objective`: loss weights, the per-target surrogate distance, the nearest training target;
- `reference`: the plain `torch.optim.Adam` loop, the yardstick;
- `fast`, `torch_kernel`, `numba_kernel`: the same Adam without per-step framework overhead,
  on the surrogate's parameters as numpy arrays (`weights`);
- `retargeter`: the Retargeter, target blendshapes -> safe integer commands;
- `tuning`: a learning rate chosen by the surrogate distance, as the paper chose its own;
- `paper`: the paper's recipe as written (rest start, 200 steps, clip at the end, no skin
  phase, lr chosen by `tuning`), scored beside the default.

Dependencies point one way: paper -> tuning -> retargeter -> reference and fast; fast -> torch_kernel and
numba_kernel -> weights; settings and objective are leaves any of them may use. No cycles:
setup.cfg's import-linter contract checks it.
"""

from face_retarget.method.solver.fast import (
    SurrogateWeights,
    fast_adam_solve,
    numba_available,
    solve_normalised_np,
    surrogate_weights,
    warm_up,
)
from face_retarget.method.solver.objective import (
    loss_weights,
    nearest_neighbour_index,
    surrogate_distance,
)
from face_retarget.method.solver.paper import PaperTuning, paper_retargeter
from face_retarget.method.solver.reference import adam_solve
from face_retarget.method.solver.retargeter import Retargeter, load_retargeter
from face_retarget.method.solver.settings import (
    DEFAULT_LR,
    DEFAULT_STEPS,
    INIT_STRATEGIES,
    KERNELS,
    PROJECTIONS,
    SolverSettings,
    default_solver_settings,
)
from face_retarget.method.solver.tuning import LR_CANDIDATES, LrChoice, choose_lr

__all__ = [
    'DEFAULT_LR', 'DEFAULT_STEPS', 'INIT_STRATEGIES', 'KERNELS', 'LR_CANDIDATES', 'PROJECTIONS',
    'LrChoice', 'PaperTuning', 'Retargeter', 'SolverSettings', 'SurrogateWeights', 'adam_solve',
    'choose_lr', 'default_solver_settings', 'fast_adam_solve', 'load_retargeter', 'loss_weights',
    'nearest_neighbour_index', 'numba_available', 'paper_retargeter', 'solve_normalised_np',
    'surrogate_distance', 'surrogate_weights', 'warm_up',
]
