"""The paper's baselines (IV-A): target blendshapes (N, 52) -> safe commands (N, C).

Every baseline ends in `RobotDescription.make_safe` (round, clip, skin constraint), the same
post-processing as the surrogate method, so that only the mapping itself is compared.
"""

from __future__ import annotations

import numpy as np
import torch

from face_retarget.face.robot import RobotDescription
from face_retarget.method.model import SurrogateConfig, SurrogateMLP
from face_retarget.method.solver.objective import nearest_neighbour_index


class RandomBaseline:
    """Random commands drawn with the collection's sampling rule (a reference floor)."""

    def __init__(self, robot: RobotDescription, seed: int = 0) -> None:
        self.robot = robot
        self.rng = np.random.default_rng(seed)

    def __call__(self, targets: np.ndarray) -> np.ndarray:
        """Random safe commands, one row per target."""
        n = np.atleast_2d(targets).shape[0]
        return self.robot.make_safe(self.robot.sample_commands(self.rng, n))


class NearestNeighbourBaseline:
    """The commands of the training sample whose blendshapes are L1-nearest to the target."""

    def __init__(self, robot: RobotDescription, train_commands: np.ndarray,
                 train_targets: np.ndarray) -> None:
        if train_commands.shape[0] != train_targets.shape[0] or train_commands.shape[0] == 0:
            raise ValueError('nearest neighbour needs matching, non-empty commands and targets')
        self.robot = robot
        self.commands = np.asarray(train_commands, dtype=np.float64)
        self.targets = np.asarray(train_targets, dtype=np.float64)

    def __call__(self, targets: np.ndarray) -> np.ndarray:
        """The commands of each target's L1-nearest training target."""
        idx = nearest_neighbour_index(self.targets, np.atleast_2d(targets),
                                      self.robot.blendshape_indices)
        return self.robot.make_safe(self.commands[idx])


class LinearRegressionBaseline:
    """Least squares (with intercept) from calibrated blendshapes to normalised commands."""

    def __init__(self, robot: RobotDescription, train_commands: np.ndarray,
                 train_targets: np.ndarray) -> None:
        self.robot = robot
        design = np.hstack([np.asarray(train_targets, dtype=np.float64),
                            np.ones((train_targets.shape[0], 1))])
        # lstsq gives the minimum-norm solution for shapes that never move (constant columns).
        self.coef, *_ = np.linalg.lstsq(design, robot.normalise(train_commands), rcond=None)

    def __call__(self, targets: np.ndarray) -> np.ndarray:
        """The linear map's commands, clipped to range and made safe."""
        targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
        x = np.hstack([targets, np.ones((targets.shape[0], 1))]) @ self.coef
        return self.robot.make_safe(self.robot.denormalise(np.clip(x, -1.0, 1.0)))


class InverseNetworkBaseline:
    """A network trained from blendshapes to commands (method.training.train_inverse).

    Its output in [0, 1] is (x~ + 1) / 2, so x~ = 2 out - 1.
    """

    def __init__(self, robot: RobotDescription, network: SurrogateMLP) -> None:
        if network.config['num_actuators'] != 52 or \
                network.config['num_blendshapes'] != robot.num_actuators:
            raise ValueError(
                f'inverse network maps {network.config["num_actuators"]} -> '
                f'{network.config["num_blendshapes"]}, need 52 -> {robot.num_actuators}')
        self.robot = robot
        self.network = network.eval()

    def __call__(self, targets: np.ndarray) -> np.ndarray:
        """The network's commands, made safe."""
        with torch.no_grad():
            out = self.network(torch.as_tensor(np.atleast_2d(targets), dtype=torch.float32))
        return self.robot.make_safe(self.robot.denormalise(2.0 * out.numpy() - 1.0))


def inverse_network_from_state(
    config: SurrogateConfig, state: dict[str, torch.Tensor]
) -> SurrogateMLP:
    """Rebuild the inverse network stored in a model file's extra state."""
    net = SurrogateMLP(**config)
    net.load_state_dict(state)
    return net.eval()
