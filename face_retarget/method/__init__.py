"""The paper's method (III-B, III-C) and what it is compared with (IV-A).

- `model`: the surrogate MLP (normalised commands -> calibrated blendshapes) and model files;
- `training`: Smooth L1 training, grid search, early stopping (surrogate and inverse baseline);
- `distillation`: an additive teacher's pseudo-samples for small collections (beyond the paper);
- `saturation`: outputs dead on every training sample (Hardsigmoid's flat ends), refit;
- `solver`: gradient descent on the commands through the surrogate, and the Retargeter;
- `amortized`, `amortized_training`: one network pass trained through the frozen surrogate;
- `baselines`: random, nearest neighbour, linear regression, the inverse network;
- `streaming`: a stream of targets solved frame by frame (warm starts), as the optimiser does.

torch and numpy; no ROS.
"""

from face_retarget.method.amortized import (
    AMORTIZED_METHODS,
    amortized_methods,
    amortized_refine_solve,
    amortized_solve,
    has_amortized,
)
from face_retarget.method.amortized_training import (
    amortize_collection,
    surrogate_split,
    train_amortized,
)
from face_retarget.method.model import (
    MODEL_FORMAT,
    ModelBundle,
    ModelFileError,
    SurrogateMLP,
    load_model,
    save_model,
)
from face_retarget.method.solver import Retargeter, load_retargeter
from face_retarget.method.streaming import (
    LIVE_METHODS,
    WARM_START_MODES,
    StreamSolver,
    WarmStart,
    live_method,
)
from face_retarget.method.training import TrainConfig, fit_model, grid_configs

__all__ = [
    'AMORTIZED_METHODS', 'LIVE_METHODS', 'MODEL_FORMAT', 'WARM_START_MODES', 'ModelBundle',
    'ModelFileError', 'Retargeter', 'StreamSolver', 'SurrogateMLP', 'TrainConfig', 'WarmStart',
    'amortize_collection', 'amortized_methods', 'amortized_refine_solve', 'amortized_solve',
    'fit_model', 'grid_configs', 'has_amortized', 'live_method', 'load_model',
    'load_retargeter', 'save_model', 'surrogate_split', 'train_amortized',
]
