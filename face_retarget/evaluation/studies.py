"""Solver studies (paper, IV-C and III-C's choices): start x projection x skin phase, and the
error against optimisation steps (Fig. 4), all in closed loop on the face."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from face_retarget.evaluation.closed_loop import measure
from face_retarget.face.backend import FaceBackend
from face_retarget.method.solver.objective import surrogate_distance
from face_retarget.method.solver.retargeter import Retargeter
from face_retarget.method.solver.settings import DEFAULT_SKIN_REFINE, INIT_STRATEGIES, PROJECTIONS
from face_retarget.method.solver.tuning import LR_CANDIDATES

DEFAULT_STEP_SWEEP = (0, 10, 25, 50, 100, 200, 400)
DEFAULT_LR_SWEEP = LR_CANDIDATES   # the rates `train` chooses among, checked on the face


def compare_solvers(
    retargeter: Retargeter,
    targets: np.ndarray,
    backend: FaceBackend,
    weights: np.ndarray,
    *,
    inits: Sequence[str] = INIT_STRATEGIES,
    projections: Sequence[str] = PROJECTIONS,
    skin_refines: Sequence[float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Start x projection x skin refinement: closed-loop BD / wBD, surrogate distance, time.

    The surrogate distance is that of the *sent* (rounded, skin-constrained) commands.
    """
    if skin_refines is None:
        skin_refines = sorted({0.0, retargeter.skin_refine or DEFAULT_SKIN_REFINE})
    rows = []
    for init in inits:
        for projection in projections:
            for refine in skin_refines:
                name = f'{init}/{projection}/refine {refine:g}'
                if progress:
                    progress(name)
                r = dataclasses.replace(retargeter, init=init, projection=projection,
                                        skin_refine=float(refine))
                rows.append({'init': init, 'projection': projection, 'skin_refine': float(refine),
                             **_closed_loop_row(r, targets, backend, weights, name)})
    return rows


def _closed_loop_row(r: Retargeter, targets: np.ndarray, backend: FaceBackend,
                     weights: np.ndarray, name: str, distance: bool = True) -> dict[str, float]:
    """One study row: `r` solves `targets` (timed), the face reads its commands: closed-loop
    BD / wBD with their CIs, ms per target and (with `distance`) the surrogate distance of
    the sent commands."""
    start = time.perf_counter()
    commands = r.solve(targets)
    seconds = time.perf_counter() - start
    m = measure(commands, targets, backend, r.robot, r.robot_default, weights, seconds, name)
    row = {'bd': m.bd.mean, 'bd_ci': m.bd.ci, 'wbd': m.wbd.mean, 'wbd_ci': m.wbd.ci,
           'ms_per_target': m.ms_per_target}
    if distance:
        row['surrogate_distance'] = float(surrogate_distance(
            r.surrogate, r.robot.normalise(commands), targets, r.robot.blendshape_mask).mean())
    return row


def steps_sweep(
    retargeter: Retargeter,
    targets: np.ndarray,
    backend: FaceBackend,
    weights: np.ndarray,
    steps: Sequence[int] = DEFAULT_STEP_SWEEP,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """The paper's Fig. 4: closed-loop error and solve time against optimisation steps."""
    rows = []
    for n in steps:
        if progress:
            progress(f'{n} steps')
        rows.append({'steps': int(n), **_closed_loop_row(
            dataclasses.replace(retargeter, steps=int(n)), targets, backend, weights,
            f'{n} steps', distance=False)})   # Fig. 4: error and time only
    return rows


def lr_sweep(
    retargeter: Retargeter,
    targets: np.ndarray,
    backend: FaceBackend,
    weights: np.ndarray,
    lrs: Sequence[float] = DEFAULT_LR_SWEEP,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """The solver's learning rate (the paper picked it by trial): closed-loop BD / wBD, the
    surrogate distance of the sent commands and the time, at each rate."""
    rows = []
    for lr in lrs:
        if progress:
            progress(f'lr {lr:g}')
        rows.append({'lr': float(lr), **_closed_loop_row(
            dataclasses.replace(retargeter, lr=float(lr)), targets, backend, weights,
            f'lr {lr:g}')})
    return rows


def best_solver(rows: Sequence[Mapping[str, Any]], metric: str = 'bd') -> Mapping[str, Any]:
    """The row with the lowest closed-loop error."""
    return min(rows, key=lambda row: row[metric])
