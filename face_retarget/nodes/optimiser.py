"""`optimiser`: blendshapes/target -> commands/solved, by gradient descent through the model.

Targets arrive at up to 60 Hz and a solve takes longer than a frame, so the subscription only
keeps the newest target and a worker thread solves whatever is newest when it is free: no
backlog ever builds up. Warm start: when the new target is close to the last solved one (mean
absolute difference under `warm_threshold`), the solve starts from the previous solution with
`warm_steps` steps; otherwise from the model's default start with `steps` (a distant start
would only slow it down). `method` amortized / amortized_refine replaces the optimisation by
one pass of the network trained through the surrogate (plus a few steps), for frame rate on a
plain CPU.
"""

from __future__ import annotations

import sys
import threading

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray

from face_retarget import load_retargeter
from face_retarget.face import arkit
from face_retarget.face.robot import RobotDescriptionError, load_robot
from face_retarget.method.amortized import AMORTIZED_METHODS, amortized_methods, has_amortized
from face_retarget.method.model import ModelFileError
from face_retarget.method.solver import fast
from face_retarget.nodes.common import (
    ACTUATORS,
    COMMAND_QOS,
    SENSOR_QOS,
    StartupError,
    ThrottledWarnings,
    create_or_exit,
    declare,
    from_msg,
    to_msg,
)


class OptimiserNode(Node):
    def __init__(self) -> None:
        super().__init__('optimiser')
        model = declare(self, 'model', '', 'model file (face-retarget train)', read_only=True)
        robot_path = declare(self, 'robot', '',
                             "robot description YAML the model must fit (default: package's nikola)",
                             read_only=True)
        self.method = declare(self, 'method', 'adam',
                              f'adam (optimise through the surrogate) or one of {AMORTIZED_METHODS} '
                              '(one network pass, needs face-retarget train-amortized)', read_only=True)
        self.steps = declare(self, 'steps', 200, "Adam steps from the model's default start",
                             lo=1, hi=10000, integer=True)
        self.warm_steps = declare(self, 'warm_steps', 50, 'Adam steps from the previous solution',
                                  lo=1, hi=10000, integer=True)
        self.warm_threshold = declare(self, 'warm_threshold', 0.05,
                                      'mean |target change| under which to warm start', lo=0.0, hi=1.0)
        threads = declare(self, 'torch_threads', 0, 'CPU threads for torch (0: its default)',
                          lo=0, hi=256, integer=True, read_only=True)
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
        if self.method not in ('adam', *AMORTIZED_METHODS):
            raise StartupError(f"method {self.method!r} is not 'adam' or one of {AMORTIZED_METHODS}")
        self._one_pass = None
        if self.method != 'adam':
            if not has_amortized(self.retargeter.bundle):
                raise StartupError(f'method {self.method}: {model} has no amortized network '
                                   '(add one with face-retarget train-amortized)')
            self._one_pass = amortized_methods(self.retargeter.bundle)[self.method]
        self.robot = robot
        self.warnings = ThrottledWarnings(self)
        self.publisher = self.create_publisher(Float32MultiArray, 'commands/solved', COMMAND_QOS)
        self._cond = threading.Condition()
        self._newest: np.ndarray | None = None
        self._stop = False
        self._previous: tuple[np.ndarray, np.ndarray] | None = None  # (target, normalised x)
        self.solved = 0
        self.create_subscription(Float32MultiArray, 'blendshapes/target', self._on_target, SENSOR_QOS)
        self._worker = threading.Thread(target=self._solve_loop, daemon=True)
        self._worker.start()
        self.get_logger().info(f'model {model} for robot {robot.name!r} ({robot.num_actuators} '
                               'actuators)')

    def _on_target(self, msg: Float32MultiArray) -> None:
        try:
            target = from_msg(msg, arkit.NUM_BLENDSHAPES, 'blendshapes/target')
        except ValueError as exc:
            self.warnings.warn('bad_target', f'dropped target: {exc}')
            return
        with self._cond:
            self._newest = np.clip(target, 0.0, 1.0)  # replaces any unsolved one
            self._cond.notify()

    def _solve_loop(self) -> None:
        # Compile the solver kernel here, before the first frame, not in the constructor:
        # a first compile takes seconds and the node must stay responsive to SIGINT.
        fast.warm_up()
        while True:
            with self._cond:
                while self._newest is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                target, self._newest = self._newest, None
            if self._one_pass is not None:
                commands = self._one_pass(target[None, :])[0]
                if self._stop:
                    return
                self.publisher.publish(to_msg(commands, ACTUATORS))
                self.solved += 1
                continue
            x0, steps = None, self.steps
            if self._previous is not None:
                last_target, last_x = self._previous
                if np.abs(target - last_target).mean() < self.warm_threshold:
                    x0, steps = last_x, self.warm_steps
            x = self.retargeter.solve_normalised(target[None, :], x0, steps=steps)
            self._previous = (target, x)
            commands = self.retargeter.to_commands(x)[0]
            if self._stop:
                return
            self.publisher.publish(to_msg(commands, ACTUATORS))
            self.solved += 1

    def destroy_node(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._worker.join(timeout=5.0)
        super().destroy_node()


def main(args=None) -> int:
    rclpy.init(args=args)
    node = create_or_exit(OptimiserNode, 'optimiser')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
