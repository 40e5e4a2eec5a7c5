"""Amortized retargeting: one network pass from target blendshapes to commands.

`amortized` = the inverse network alone; `amortized_refine` = its output as the start of a few
fast-solver Adam steps. Both return normalised commands; `amortized_methods` wraps them as
evaluation methods (targets -> safe integer commands). How the network is trained, through the
frozen surrogate and never on collected commands, is `method.amortized_training`.

The network is stored in the model file: weights in `extra_state['amortized']`, its
architecture and training summary in `metadata['amortized']`.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import nn

from face_retarget.face import arkit
from face_retarget.face.arkit import checked_blendshapes
from face_retarget.method.model import ModelBundle, ModelFileError, SurrogateConfig, SurrogateMLP
from face_retarget.method.solver.retargeter import Retargeter

AMORTIZED_KEY = 'amortized'
DEFAULT_REFINE_STEPS = 10
DEFAULT_REFINE_LR = 0.02     # smaller than the cold-start 0.05: the start is already close


class AmortizedError(ModelFileError):
    """A model file without an (intact) amortized network."""


AMORTIZED_METHODS = ('amortized', 'amortized_refine')   # names of the evaluation methods


class InverseMLP(nn.Module):
    """Calibrated targets (N, 52) -> normalised commands (N, C) in (-1, 1).

    The body is the surrogate's residual MLP run the other way round (52 inputs, C outputs);
    its pre-activation output is squashed by tanh so commands always lie in range.
    """

    def __init__(
        self, num_actuators: int, num_blendshapes: int = arkit.NUM_BLENDSHAPES, hidden: int = 256,
        depth: int = 3, activation: str = 'silu',
    ) -> None:
        super().__init__()
        self.config: SurrogateConfig = {
            'num_actuators': num_actuators, 'num_blendshapes': num_blendshapes,
            'hidden': hidden, 'depth': depth, 'activation': activation,
        }
        self.body = SurrogateMLP(num_blendshapes, num_actuators, hidden=hidden, depth=depth,
                                 activation=activation)

    def forward(self, targets: torch.Tensor) -> torch.Tensor:
        """Normalised commands (N, C) in (-1, 1) for calibrated targets (N, 52)."""
        return torch.tanh(self.body.logits(targets))


def skin_constraint_normalised(x: torch.Tensor, pairs: tuple[tuple[int, int], ...]) -> torch.Tensor:
    """`RobotDescription.skin_constraint` on normalised commands, differentiable.

    The activation above min is x~ + 1; for each pair the smaller is subtracted from the larger
    and the smaller side set to min, in the same order as the numpy version.
    """
    if not pairs:
        return x
    cols = list((x + 1.0).unbind(dim=1))
    for i, j in pairs:
        cols[i], cols[j] = torch.relu(cols[i] - cols[j]), torch.relu(cols[j] - cols[i])
    return torch.stack(cols, dim=1) - 1.0


@dataclass
class AmortizedTraining:
    """The result of `method.amortized_training.train_amortized`: the network and what its
    training did."""

    net: InverseMLP
    info: dict[str, Any] = field(default_factory=dict)


def attach_amortized(bundle: ModelBundle, training: AmortizedTraining) -> None:
    """Put the network into the bundle (save it with method.model.save_model)."""
    bundle.extra_state[AMORTIZED_KEY] = {
        k: v.detach().cpu() for k, v in training.net.state_dict().items()
    }
    bundle.metadata[AMORTIZED_KEY] = {'architecture': training.net.config, **training.info}
    _NETS.pop(id(bundle), None)


# Built networks per bundle id: (a weak reference to the bundle, the state they were built
# from, the network, its device); an entry goes when its bundle does.
_NetState = dict[str, torch.Tensor]
_NETS: dict[int, tuple[weakref.ref[ModelBundle], _NetState | None, InverseMLP, torch.device]] = {}


def load_amortized(bundle: ModelBundle) -> InverseMLP:
    """The bundle's inverse network (built once per bundle, then cached)."""
    state = bundle.extra_state.get(AMORTIZED_KEY)
    cached = _NETS.get(id(bundle))
    if cached is not None and cached[0]() is bundle and cached[1] is state:
        return cached[2]
    return _load_amortized(bundle, state)[0]


def _load_amortized(
    bundle: ModelBundle, state: _NetState | None
) -> tuple[InverseMLP, torch.device]:
    meta = bundle.metadata.get(AMORTIZED_KEY)
    if state is None or not isinstance(meta, dict):
        raise AmortizedError(
            'the model file has no amortized network; add one with '
            '`face-retarget train-amortized --model MODEL --bags BAG...`'
        )
    try:
        net = InverseMLP(**meta['architecture'])
        net.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise AmortizedError(f'the amortized network in the model file is malformed: {exc}') from None
    if net.config['num_actuators'] != bundle.robot.num_actuators:
        raise AmortizedError(
            f'the amortized network outputs {net.config["num_actuators"]} commands, the robot has '
            f'{bundle.robot.num_actuators}'
        )
    device = next(bundle.surrogate.parameters()).device
    net = net.to(device).eval()
    for p in net.parameters():
        p.requires_grad_(False)
    key = id(bundle)

    def forget(_ref: weakref.ref[ModelBundle]) -> None:
        _NETS.pop(key, None)

    _NETS[key] = (weakref.ref(bundle, forget), state, net, device)
    return net, device


def has_amortized(bundle: ModelBundle) -> bool:
    """Whether the model file carries an amortized network."""
    return AMORTIZED_KEY in bundle.extra_state and AMORTIZED_KEY in bundle.metadata


def _net_pass(bundle: ModelBundle, targets: NDArray[np.float32]) -> NDArray[np.float32]:
    state = bundle.extra_state.get(AMORTIZED_KEY)
    cached = _NETS.get(id(bundle))
    if cached is not None and cached[0]() is bundle and cached[1] is state:
        net, device = cached[2], cached[3]
    else:
        net, device = _load_amortized(bundle, state)
    with torch.inference_mode():
        x = skin_constraint_normalised(net(torch.from_numpy(targets).to(device)),
                                       bundle.robot.antagonistic_pairs)
    commands: NDArray[np.float32] = x.cpu().numpy()
    return commands


def amortized_solve(bundle: ModelBundle, targets: ArrayLike) -> NDArray[np.float64]:
    """One network pass: calibrated targets (N, 52) -> normalised commands (N, C) in [-1, 1]."""
    return _net_pass(bundle, checked_blendshapes(targets)).astype(np.float64)


def amortized_refine_solve(
    bundle: ModelBundle, targets: ArrayLike, steps: int = DEFAULT_REFINE_STEPS,
    lr: float = DEFAULT_REFINE_LR, kernel: str = 'auto',
) -> NDArray[np.float64]:
    """The network's commands refined by `steps` steps of the Retargeter's own solver (its
    skin-aware phase included), warm-started from the network: normalised (N, C)."""
    checked = checked_blendshapes(targets)
    retargeter = Retargeter(bundle, steps=steps, lr=lr, kernel=kernel)
    return retargeter.solve_normalised(checked, _net_pass(bundle, checked), steps=steps)


def amortized_methods(
    bundle: ModelBundle, refine_steps: int = DEFAULT_REFINE_STEPS
) -> dict[str, Callable[[NDArray[np.float64]], NDArray[np.int64]]]:
    """Evaluation methods `amortized` and `amortized_refine`: targets -> safe integer commands."""
    robot = bundle.robot

    def safe(normalised: NDArray[np.float64]) -> NDArray[np.int64]:
        return robot.make_safe(robot.denormalise(normalised)).astype(np.int64)

    def amortized(targets: NDArray[np.float64]) -> NDArray[np.int64]:
        return safe(amortized_solve(bundle, targets))

    def amortized_refine(targets: NDArray[np.float64]) -> NDArray[np.int64]:
        return safe(amortized_refine_solve(bundle, targets, steps=refine_steps))

    return {'amortized': amortized, 'amortized_refine': amortized_refine}
