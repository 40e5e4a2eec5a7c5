"""`optimiser`: blendshapes/target -> commands/solved, by gradient descent through the model.

Targets arrive at up to 60 Hz and a solve takes longer than a frame, so a worker thread
(`live.solving.NewestWorker`) solves whatever target is newest when it is free: no backlog ever
builds up. A solve that raises is logged (rate-limited, with the reason) and the worker serves
the next target. Warm start (`method.streaming.StreamSolver`): when the new target is close to
the last solved one (mean absolute difference under `warm_threshold`), a solve starts from the
previous solution with `warm_steps` steps; `warm_start` `best` (the default) also solves from the
model's default start with `steps` and keeps the better (so the live face scores as the offline
method does), `paper` uses the warm start alone, `off` never. `steps`, `warm_steps`,
`warm_threshold` and `warm_start` take effect when set at run time; `model`, `robot`, `method`
and `torch_threads` are read-only.
`method` `auto` (the default) runs amortized_refine when the model has the network and adam
otherwise (`method.streaming.live_method`); amortized / amortized_refine replace the
optimisation by one pass of the network trained through the surrogate (plus a few steps).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget import load_retargeter
from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.live.solving import NewestWorker
from face_retarget.method.amortized import amortized_methods
from face_retarget.method.model import ModelFileError
from face_retarget.method.solver import fast
from face_retarget.method.streaming import (
    LIVE_METHODS,
    WARM_START_MODES,
    StreamSolver,
    WarmStart,
    live_method,
)
from face_retarget.nodes.common import (
    ACTUATORS,
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    blendshapes_from_msg,
    declare,
    run_node,
    setter,
    to_msg,
)


def _check_warm_mode(value: object) -> None:
    """Refuse a warm start mode the solver does not know."""
    if value not in WARM_START_MODES:
        raise ValueError(f'{value!r} is not one of {WARM_START_MODES}')


class OptimiserNode(Node):
    """blendshapes/target -> commands/solved, solving only the newest target."""

    def __init__(self) -> None:
        super().__init__('optimiser')
        model = declare(self, 'model', '', 'model file (face-retarget train)')
        robot_path = declare(self, 'robot', '',
                             "robot description YAML the model must fit (default: package's nikola)")
        requested = declare(self, 'method', 'auto',
                            f'one of {LIVE_METHODS}: auto = amortized_refine when the model has '
                            'the network (face-retarget train-amortized), else adam')
        self.stream: StreamSolver | None = None
        warm = self.warm_start = WarmStart(200, 50, 0.05)
        self.warm_mode = declare(self, 'warm_start', 'best',
                                 f'one of {WARM_START_MODES}: warm and default start, the '
                                 'better kept (best), warm alone (paper), never (off)',
                                 on_set=self._set_warm_mode, check=_check_warm_mode)
        warm.steps = declare(self, 'steps', warm.steps, "Adam steps from the model's default start",
                             lo=1, hi=10000, integer=True, on_set=setter(warm, 'steps'))
        warm.warm_steps = declare(self, 'warm_steps', warm.warm_steps,
                                  'Adam steps from the previous solution', lo=1, hi=10000,
                                  integer=True, on_set=setter(warm, 'warm_steps'))
        warm.threshold = declare(self, 'warm_threshold', warm.threshold,
                                 'mean |target change| under which to warm start', lo=0.0, hi=1.0,
                                 on_set=setter(warm, 'threshold'))
        threads = declare(self, 'torch_threads', 0, 'CPU threads for torch (0: its default)',
                          lo=0, hi=256, integer=True)
        if threads:
            import torch

            torch.set_num_threads(threads)
        if not model:
            raise StartupError('parameter model is required (a model file from face-retarget train)')
        try:
            robot = load_robot(robot_path or None)
            self.retargeter = load_retargeter(model, robot=robot)
        except (ModelFileError, RobotDescriptionError) as exc:
            raise StartupError(str(exc)) from None
        try:
            self.method = live_method(requested, self.retargeter.bundle)
        except ValueError as exc:
            raise StartupError(f'{exc} ({model})') from None
        self._one_pass: Callable[[np.ndarray], np.ndarray] | None = None
        if self.method != 'adam':
            self._one_pass = amortized_methods(self.retargeter.bundle)[self.method]
        self.stream = StreamSolver(self.retargeter, mode=self.warm_mode)
        self.stream.warm = warm   # the one the parameters set
        self.robot = robot
        self.warnings = ThrottledWarnings(self)
        self.publisher = self.create_publisher(Float32MultiArray, 'commands/solved', COMMAND_QOS)
        self.create_subscription(Float32MultiArray, 'blendshapes/target', self._on_target, SENSOR_QOS)
        # Compile the solver kernel in the worker, before the first frame, not here: a first
        # compile takes seconds and the node must stay responsive to SIGINT.
        self.worker = NewestWorker(self._solve, self._solve_failed, prepare=fast.warm_up)
        self.get_logger().info(f'model {model} for robot {robot.name!r} ({robot.num_actuators} '
                               f'actuators), method {self.method}')

    def _on_target(self, msg: Float32MultiArray) -> None:
        try:
            target = blendshapes_from_msg(msg, 'blendshapes/target')
        except ValueError as exc:
            self.warnings.warn('bad_target', f'dropped target: {exc}')
            return
        self.worker.submit(np.clip(target, 0.0, 1.0))  # replaces any unsolved one

    def _solve(self, target: np.ndarray) -> None:
        """One target -> commands/solved (in the worker thread)."""
        if self._one_pass is not None:
            commands = self._one_pass(target[None, :])[0]
        else:
            assert self.stream is not None  # built with the node
            commands = self.stream.solve(target)
        if not self.worker.stopping:
            self.publisher.publish(to_msg(commands, ACTUATORS))

    def _set_warm_mode(self, mode: str) -> None:
        if self.stream is not None:
            self.stream.mode = mode

    def _solve_failed(self, exc: Exception) -> None:
        # Rate-limited per kind of failure; the worker goes on with the next target.
        self.warnings.error(f'solve_failed:{type(exc).__name__}',
                            f'solve failed, target dropped ({type(exc).__name__}: {exc}); '
                            'still serving the next target')

    @property
    def solved(self) -> int:
        """Targets solved so far."""
        return self.worker.handled

    def destroy_node(self) -> None:
        """Let the worker finish its solve, then stop."""
        self.worker.close(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """The `optimiser` executable: run the node until SIGINT."""
    return run_node(OptimiserNode, 'optimiser', args)


if __name__ == '__main__':
    sys.exit(main())
