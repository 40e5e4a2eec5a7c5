"""Measuring the method (paper, IV): metrics, closed-loop evaluation, studies and reports.

- `metrics`: BD, wBD and their confidence intervals;
- `methods`: the registry of evaluation methods (the paper's baselines, ours, amortized);
- `closed_loop`: robot test splits and human takes as targets, every method in closed loop;
- `studies`: start x projection x skin phase, and error against optimisation steps (Fig. 4);
- `motion`: a face that moves in time as a person sees it: motion to mimic, tracking, jitter;
- `live_path`: the live path (driver, moving face, camera) simulated without ROS, in seconds;
- `report`: Markdown tables and PNG plots; `machine`: what machine produced a report.

No ROS.
"""

from face_retarget.evaluation.closed_loop import (
    DEFAULT_HUMAN_SAMPLES,
    EvaluationResult,
    MethodResult,
    RobotSplit,
    closed_loop,
    evaluate_methods,
    human_targets,
    measure,
    model_mean,
    model_split,
    targets_split,
)
from face_retarget.evaluation.live_path import PathTiming, simulate_live_path
from face_retarget.evaluation.machine import machine_info, machine_markdown
from face_retarget.evaluation.methods import (
    BASELINES,
    DEFAULT_METHODS,
    METHODS,
    EvaluationContext,
    Method,
    build_methods,
    default_methods,
    register_method,
)
from face_retarget.evaluation.metrics import (
    MeanCI,
    RatioCI,
    blendshape_distance,
    mean_ci,
    wbd_weights,
    weighted_blendshape_distance,
)
from face_retarget.evaluation.motion import (
    Tracking,
    jitter,
    motion_to_mimic,
    score_stream,
    tracking,
)
from face_retarget.evaluation.studies import (
    DEFAULT_STEP_SWEEP,
    best_solver,
    compare_solvers,
    steps_sweep,
)

__all__ = [
    'BASELINES', 'DEFAULT_HUMAN_SAMPLES', 'DEFAULT_METHODS', 'DEFAULT_STEP_SWEEP', 'METHODS',
    'EvaluationContext', 'EvaluationResult', 'MeanCI', 'Method', 'MethodResult', 'PathTiming',
    'RatioCI', 'RobotSplit',
    'Tracking', 'best_solver', 'blendshape_distance', 'build_methods', 'closed_loop',
    'compare_solvers', 'default_methods', 'evaluate_methods', 'human_targets', 'jitter',
    'machine_info', 'machine_markdown', 'mean_ci', 'measure', 'model_mean', 'model_split', 'motion_to_mimic',
    'register_method', 'score_stream', 'simulate_live_path', 'steps_sweep', 'targets_split',
    'tracking', 'wbd_weights',
    'weighted_blendshape_distance',
]
