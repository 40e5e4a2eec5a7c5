"""The surrogate: an MLP from normalised commands to calibrated blendshapes (paper, III-B).

    y_hat = Hardsigmoid(W_out h_L + b),  h_0 = act(W_in x~ + b),  h_l = h_{l-1} + act(W_l h_{l-1} + b)

and the model file that carries it between machines. A model file is data, never code: it is
written with `torch.save` of tensors and a JSON string, and read with
`torch.load(weights_only=True)`, which refuses pickled objects.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict, cast

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from face_retarget.face.robot import RobotDescription, RobotDescriptionError, robot_from_yaml

MODEL_FORMAT = 'face_retarget.model/1'

ACTIVATIONS: dict[str, type[nn.Module]] = {'silu': nn.SiLU, 'relu': nn.ReLU, 'elu': nn.ELU}


class ModelFileError(ValueError):
    """A model file that is corrupt, not ours, or made for another robot."""


class SurrogateConfig(TypedDict):
    """A SurrogateMLP's constructor arguments, as model files record them ('architecture')."""

    num_actuators: int
    num_blendshapes: int
    hidden: int
    depth: int
    activation: str


class SurrogateMLP(nn.Module):
    """Normalised commands (N, C) in [-1, 1] -> calibrated blendshapes (N, B) in [0, 1]."""

    def __init__(
        self,
        num_actuators: int,
        num_blendshapes: int = 52,
        hidden: int = 256,
        depth: int = 4,
        activation: str = 'silu',
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f'unknown activation {activation!r}; choose from {sorted(ACTIVATIONS)}')
        self.config: SurrogateConfig = {
            'num_actuators': num_actuators,
            'num_blendshapes': num_blendshapes,
            'hidden': hidden,
            'depth': depth,
            'activation': activation,
        }
        self.input = nn.Linear(num_actuators, hidden)
        self.hidden = nn.ModuleList(nn.Linear(hidden, hidden) for _ in range(depth))
        self.output = nn.Linear(hidden, num_blendshapes)
        self.act = ACTIVATIONS[activation]()

    @property
    def hidden_layers(self) -> list[nn.Linear]:
        """The residual hidden layers in order (a ModuleList is typed as holding any Module)."""
        return [cast(nn.Linear, layer) for layer in self.hidden]

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The last hidden layer's activations h_L (N, hidden)."""
        h: torch.Tensor = self.act(self.input(x))
        for layer in self.hidden:
            h = h + self.act(layer(h))  # skip connection: stable gradients (paper, ref. [21])
        return h

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Pre-activation output; Hardsigmoid(logits) is the prediction."""
        z: torch.Tensor = self.output(self.features(x))
        return z

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predicted calibrated blendshapes (N, B) in [0, 1]."""
        return nn.functional.hardsigmoid(self.logits(x))


@dataclass
class ModelBundle:
    """Everything a model file holds: networks, robot, calibration and provenance."""

    surrogate: SurrogateMLP
    robot: RobotDescription
    robot_default: NDArray[np.float64]                 # (52,) raw resting read-out
    metadata: dict[str, Any] = field(default_factory=dict)
    extra_state: dict[str, dict[str, torch.Tensor]] = field(default_factory=dict)

    @property
    def blendshape_names(self) -> list[str]:
        """The blendshape order the model file was written with."""
        return list(self.metadata.get('blendshape_names', []))


def save_model(path: str | Path, bundle: ModelBundle) -> None:
    """Write a model file atomically (a crash never leaves a half-written model)."""
    from face_retarget.face import arkit

    meta = dict(bundle.metadata)
    meta.update({
        'format': MODEL_FORMAT,
        'robot_description': bundle.robot.to_yaml(),
        'robot_fingerprint': bundle.robot.fingerprint(),
        'robot_name': bundle.robot.name,
        'blendshape_names': list(arkit.ARKIT_NAMES),
        'normalisation': {
            'lower': bundle.robot.lower.tolist(),
            'upper': bundle.robot.upper.tolist(),
            'formula': 'x~ = 2 (x - lower) / (upper - lower) - 1',
        },
        'robot_default': np.asarray(bundle.robot_default, dtype=float).tolist(),
        'architecture': bundle.surrogate.config,
    })
    payload = {
        'format': MODEL_FORMAT,
        'metadata_json': json.dumps(meta),
        'surrogate': {k: v.detach().cpu() for k, v in bundle.surrogate.state_dict().items()},
        'extra': {
            name: {k: v.detach().cpu() for k, v in state.items()}
            for name, state in bundle.extra_state.items()
        },
    }
    path = Path(path)
    tmp = path.with_name(path.name + '.tmp')
    torch.save(payload, tmp)
    tmp.replace(path)


def load_model(
    path: str | Path, robot: RobotDescription | None = None, device: str = 'cpu'
) -> ModelBundle:
    """Read a model file without unpickling objects; refuse another robot's model."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f'{path}: no such model file')
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or hostile files
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelFileError(f'{path}: not a loadable model file (refused: {first})') from None
    if not isinstance(payload, dict) or payload.get('format') != MODEL_FORMAT:
        raise ModelFileError(f'{path}: not a face_retarget model file (format {MODEL_FORMAT})')
    try:
        meta = json.loads(payload['metadata_json'])
        model_robot = robot_from_yaml(meta['robot_description'], f'{path} (robot_description)')
        arch = meta['architecture']
        surrogate = SurrogateMLP(**arch)
        surrogate.load_state_dict(payload['surrogate'])
        default = np.asarray(meta['robot_default'], dtype=np.float64)
    except (KeyError, TypeError, ValueError, RuntimeError, RobotDescriptionError) as exc:
        # torch's shape-mismatch messages span lines: joined, so the error stays one line.
        text = ' '.join(line.strip() for line in str(exc).splitlines() if line.strip())
        raise ModelFileError(f'{path}: malformed model file: {text or type(exc).__name__}') from None
    if surrogate.config['num_actuators'] != model_robot.num_actuators or default.shape != (52,):
        raise ModelFileError(f'{path}: shapes do not match its own robot description')
    if robot is not None and robot.fingerprint() != model_robot.fingerprint():
        raise ModelFileError(
            f'{path}: model is for robot {model_robot.name!r} ({model_robot.num_actuators} '
            f'actuators, {model_robot.fingerprint()}), not {robot.name!r} '
            f'({robot.num_actuators} actuators, {robot.fingerprint()})'
        )
    surrogate.eval()
    extra = payload.get('extra') or {}
    return ModelBundle(surrogate.to(device), model_robot, default, meta, dict(extra))
