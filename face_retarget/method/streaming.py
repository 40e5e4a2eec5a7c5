"""Solving a stream of targets, frame after frame, as the optimiser node does.

The paper warm-starts each solve from the previous frame's solution when the target moved
little. On its own that is fast but can stay in a poor basin that an independent solve (the
offline method, several starts) would have left: the live face then scores worse than the
evaluated method. `StreamSolver` keeps the warm start and, in mode `best` (the default), also
solves from the default start and keeps whichever the surrogate rates closer to the target,
so the live default is at least as good as the offline solve, and as continuous as the warm
start where that wins. Modes:

* `best`: warm start (when close) and the default start, the better one kept;
* `paper`: the paper's warm start alone (warm when close, else the default start);
* `off`: every frame from the default start (the offline method, frame by frame).

`live_method` picks what the optimiser node runs by default (`auto`): the amortized network
plus a few refining steps when the model file has one (as accurate as the optimisation, in a
twentieth of its time: BENCHMARKS.md), otherwise the optimisation with warm start `best`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from face_retarget.method.amortized import AMORTIZED_METHODS, has_amortized
from face_retarget.method.model import ModelBundle
from face_retarget.method.solver.objective import surrogate_distance
from face_retarget.method.solver.retargeter import Retargeter

WARM_START_MODES = ('best', 'paper', 'off')
LIVE_METHODS = ('auto', 'adam', *AMORTIZED_METHODS)


def live_method(requested: str, bundle: ModelBundle) -> str:
    """The method `requested` names for this model: `auto` resolved; ValueError (with what
    to do) for an unknown one or an amortized one the model file lacks."""
    if requested not in LIVE_METHODS:
        raise ValueError(f'method {requested!r} is not one of {LIVE_METHODS}')
    if requested == 'auto':
        return 'amortized_refine' if has_amortized(bundle) else 'adam'
    if requested != 'adam' and not has_amortized(bundle):
        raise ValueError(f'method {requested}: the model file has no amortized network (add '
                         'one with face-retarget train-amortized)')
    return requested


class WarmStart:
    """Where the next solve starts and how many steps it takes (the settings may change live)."""

    def __init__(self, steps: int, warm_steps: int, threshold: float) -> None:
        self.steps, self.warm_steps, self.threshold = steps, warm_steps, threshold
        self._previous: tuple[np.ndarray, np.ndarray] | None = None  # (target, solution)

    def plan(self, target: np.ndarray) -> tuple[np.ndarray | None, int]:
        """(start or None for the default start, steps) for solving `target`."""
        if self._previous is not None:
            last_target, last_x = self._previous
            if np.abs(np.asarray(target) - last_target).mean() < self.threshold:
                return last_x, self.warm_steps
        return None, self.steps

    def remember(self, target: np.ndarray, solution: np.ndarray) -> None:
        """The last solved target and its (normalised) solution, for the next warm start."""
        self._previous = (np.asarray(target).copy(), np.asarray(solution).copy())

    def forget(self) -> None:
        """Start the next solve afresh."""
        self._previous = None


class StreamSolver:
    """One target at a time -> integer commands, warm-started as `mode` says."""

    def __init__(self, retargeter: Retargeter, *, mode: str = 'best', steps: int = 200,
                 warm_steps: int = 50, threshold: float = 0.05) -> None:
        if mode not in WARM_START_MODES:
            raise ValueError(f'warm start mode {mode!r} is not one of {WARM_START_MODES}')
        self.retargeter, self.mode = retargeter, mode
        self.warm = WarmStart(steps, warm_steps, threshold)
        self.warm_kept = 0     # solves where the warm start won (mode best) or was used
        self.solved = 0

    def solve_normalised(self, target: NDArray[np.float64]) -> NDArray[np.float64]:
        """(C,) normalised commands for one calibrated (52,) target."""
        target = np.asarray(target, dtype=np.float64)
        rows = target[None, :]
        start, steps = self.warm.plan(target) if self.mode != 'off' else (None, self.warm.steps)
        if start is None:
            x = self.retargeter.solve_normalised(rows, steps=steps)
        else:
            x = self.retargeter.solve_normalised(rows, start[None, :], steps=steps)
            warm_won = True
            if self.mode == 'best':
                fresh = self.retargeter.solve_normalised(rows, steps=self.warm.steps)
                mask = self.retargeter.robot.blendshape_mask
                both = np.concatenate([x, fresh])
                distance = surrogate_distance(self.retargeter.surrogate, both,
                                              np.repeat(rows, 2, axis=0), mask)
                warm_won = bool(distance[0] <= distance[1])
                x = both[:1] if warm_won else both[1:]
            self.warm_kept += warm_won
        self.solved += 1
        self.warm.remember(target, x[0])
        solution: NDArray[np.float64] = x[0]
        return solution

    def solve(self, target: NDArray[np.float64]) -> NDArray[np.int64]:
        """(C,) integer commands, safe to send, for one calibrated (52,) target."""
        commands: NDArray[np.int64] = self.retargeter.to_commands(
            self.solve_normalised(target)[None, :])[0]
        return commands
