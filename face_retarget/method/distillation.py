"""Distillation: a surrogate from few samples, taught by a model with a per-actuator prior.

Beyond the paper (issue 12: the paper's accuracy from fewer samples). Each actuator of a
face moves the skin mostly on its own, and each one's effect is a nonlinear function of its
command (a muscle stretches, then saturates). A *teacher* adds that prior to the surrogate:

    y = Hardsigmoid(MLP(x~) + sum_j A_j phi(x~_j)),   phi = K Gaussian bumps on [-1, 1]

so that a 1-D shape per actuator is learnt from every sample in which that actuator moves,
while the MLP keeps the interactions. The teacher fits few samples better than the MLP alone
(on 5000 samples of two virtual faces, less than half its validation loss), but commands
solved through it were worse at 20000 samples (robot BD 0.548 against 0.450 for about the
same validation loss: its bumps make the surface wavy for gradient descent). So it is never
solved through: it labels many more skin-safe random commands (`pseudo_samples`), and the
plain surrogate is trained on the real samples and these together, validated on real samples
only. The model file holds only that surrogate; the solver and its kernels are unchanged.

The labels are the mean of several teachers (`TeacherEnsemble`), trained alike on the same
samples from different initial weights and batch orders: a teacher's errors away from its
samples are partly its own draw, and they average out. Measured once on 2000 samples of two
virtual faces, robot BD against the paper's 20000-sample model: one teacher 1.30 / 1.34 of it,
four 1.21 / 1.25, eight 1.18 / 1.22 (one training seed each; models of different seeds differ
by up to about 10%, so the validation loss, which fell with every teacher added, is the
steadier sign). Eight is the default since 2026-12-25: a teacher trains in seconds (8 s at
2000 samples, 20 s at 5000), against a minute or more for each student, so doubling them
costs little. With eight, and the curves' 9:1 split, other20's 2000- and 5000-sample points
read robot BD 0.401 and 0.356 (random) and 0.354 (active), against 0.404, 0.360 and 0.366 for
four teachers and 8:1:1 (two training seeds, the same scoring face). Teachers train in
parallel processes where the caller gives workers (`train --workers`): the cost is K
teachers' training over that many cores.

Then born-again rounds (`train --distil-rounds R`): the kept student relabels the same
pseudo commands, and a fresh student (seed `student_seed(seed, r)`) trains on the real
samples and those labels (why it may help, not measured: the student's labels carry no
bumps, and it has already learnt what the real samples say about the interactions). A
round's student is kept only while the validation loss on the real samples falls, so the
rounds stop at the first that does not help. Measured on the default face with three training seeds (split and
initial weights 0, 1, 2; two rounds, both kept every time): robot BD at 2000 samples 0.536
-> 0.522 of a mean (better for every seed), at 5000 0.475 -> 0.466 (two of three); human BD
1.437 -> 1.443 and 1.380 -> 1.382, no change beyond the scoring noise. The validation loss
fell by 11-14% in each. On a second face (other20, one seed) robot BD went from 1.29 to 1.17
of its 20000-sample model's at 2000 samples and 1.054 -> 1.029 at 5000, human BD 1.051 ->
1.046 and 1.021 -> 1.010; at 10000 samples (default face, one seed) the validation
loss fell too, but the robot BD rose 0.440 -> 0.456. Each round costs one more student's
training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from face_retarget.face.robot import RobotDescription
from face_retarget.method.grids import TrainConfig
from face_retarget.method.model import SurrogateMLP

DEFAULT_BUMPS = 8            # Gaussian bumps per actuator (16 fitted 5k samples no better)
# In training only, the teacher's output keeps a slope of 1% beyond Hardsigmoid's [-3, 3]: the
# bumps push some logits past it early, where Hardsigmoid has no gradient, and those shapes
# never came back (other20, 2000 samples: teacher validation loss 2.2e-3 without, 1.7e-4 with).
TEACHER_LEAK = 0.01
KEPT_DISTILLED = 'distilled'   # Distillation.kept when the model's surrogate is the distilled one
PSEUDO_SEED = 0x5EED        # the pseudo commands' generator is (PSEUDO_SEED, training seed)
DEFAULT_TEACHERS = 8        # teachers whose mean labels the pseudo-samples
DEFAULT_DISTIL_ROUNDS = 2   # born-again rounds after the first student, while validation falls
TEACHER_SEED_STRIDE = 7919  # teacher k trains from seed + k * stride (teacher 0: the seed itself)

__all__ = ['DEFAULT_BUMPS', 'DEFAULT_DISTIL_ROUNDS', 'DEFAULT_TEACHERS', 'KEPT_DISTILLED',
           'AdditiveTeacher', 'Distillation', 'TeacherBuilder', 'TeacherEnsemble', 'bumps', 'label',
           'pseudo_samples', 'student_seed', 'teacher_seed']


def bumps(x: torch.Tensor, count: int) -> torch.Tensor:
    """(N, C) in [-1, 1] -> (N, C * count): Gaussian bumps of each command, one unit apart
    (centres evenly on [-1, 1], width their spacing), actuator after actuator."""
    if count < 2:
        raise ValueError(f'need at least 2 bumps per actuator, got {count}')
    centres = torch.linspace(-1.0, 1.0, count, dtype=x.dtype, device=x.device)
    width = 2.0 / (count - 1)
    return torch.exp(-(((x[..., None] - centres) / width) ** 2)).flatten(-2)


class AdditiveTeacher(nn.Module):
    """The surrogate's MLP plus a learnt 1-D function of each command, summed in logit space."""

    def __init__(self, num_actuators: int, num_blendshapes: int, config: TrainConfig,
                 bump_count: int = DEFAULT_BUMPS) -> None:
        super().__init__()
        self.bump_count = bump_count
        self.mlp = SurrogateMLP(num_actuators, num_blendshapes, config.hidden, config.depth,
                                config.activation)
        self.additive = nn.Linear(num_actuators * bump_count, num_blendshapes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predicted calibrated blendshapes (N, B): in [0, 1] in eval mode (validation and
        labelling); in training mode with TEACHER_LEAK's slope outside it."""
        z = self.mlp.logits(x) + self.additive(bumps(x, self.bump_count))
        y = nn.functional.hardsigmoid(z)
        if self.training:
            y = y + TEACHER_LEAK * ((z + 3.0) / 6.0 - y)
        return y


class TeacherEnsemble(nn.Module):
    """The mean prediction of several trained teachers: what labels the pseudo-samples."""

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if not members:
            raise ValueError('a teacher ensemble needs at least one teacher')
        self.members = nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The members' mean prediction (N, B)."""
        return torch.stack([m(x) for m in self.members]).mean(dim=0)


@dataclass(frozen=True)
class TeacherBuilder:
    """A picklable `config -> AdditiveTeacher(inputs, outputs, config, bump_count)`, for
    worker processes."""

    inputs: int
    outputs: int
    bump_count: int = DEFAULT_BUMPS

    def __call__(self, config: TrainConfig) -> AdditiveTeacher:
        """A fresh teacher of the config's MLP architecture."""
        return AdditiveTeacher(self.inputs, self.outputs, config, self.bump_count)


def teacher_seed(seed: int, k: int) -> int:
    """The training seed of teacher k of a model trained with `seed`."""
    return seed + k * TEACHER_SEED_STRIDE


def student_seed(seed: int, round_: int) -> int:
    """The training seed of the born-again student of `round_` (0: the first student, which
    trains from `seed` itself) of a model trained with `seed`."""
    return seed + round_


def label(model: nn.Module, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """A trained model's blendshapes (N, 52) for normalised commands `x` (N, C), in eval mode."""
    model.eval()
    with torch.no_grad():
        y: NDArray[np.float64] = model(torch.as_tensor(x, dtype=torch.float32)).double().numpy()
    return y


def pseudo_samples(teacher: nn.Module, robot: RobotDescription, count: int,
                   seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """`count` skin-safe random commands (the collection's own rule, normalised) and the
    teacher's blendshapes for them: what the student learns from besides the real samples."""
    if count < 0:
        raise ValueError(f'pseudo-sample count must be >= 0, got {count}')
    commands = robot.sample_commands(np.random.default_rng([PSEUDO_SEED, seed]), count)
    x = robot.normalise(commands)
    return x, label(teacher, x)


@dataclass
class Distillation:
    """How a surrogate was (or was not) taught: what its model file records.

    The distilled surrogate is kept only where its validation loss on the real samples is
    below the surrogate trained on them alone (`plain_val_loss`); otherwise the model is that
    plain surrogate, and `kept` says why. Of the born-again rounds asked for (`rounds`),
    `round_val_losses` holds each trained student's validation loss and `rounds_kept` how many
    were kept (each only while the loss fell)."""

    pseudo: int                     # teacher-labelled commands asked for
    bump_count: int
    teachers: int                   # how many teachers' mean labelled them
    teacher: dict[str, Any]         # the ensemble: its val_loss, config, each member's summary
    seconds: float                  # teachers' training and labelling
    plain_val_loss: float = float('nan')
    student_val_loss: float | None = None     # None: not trained (the teacher did no better)
    kept: str = ''
    rounds: int = 0
    round_val_losses: list[float] = field(default_factory=list)
    rounds_kept: int = 0
    rounds_seconds: float = 0.0     # the born-again students' training and labelling

    def summary(self) -> dict[str, Any]:
        """Plain data for metadata['training']['distillation']."""
        return {'pseudo_samples': self.pseudo, 'bumps_per_actuator': self.bump_count,
                'teachers': self.teachers,
                'teacher': self.teacher, 'seconds': round(self.seconds, 2),
                'plain_val_loss': self.plain_val_loss, 'student_val_loss': self.student_val_loss,
                'kept': self.kept, 'rounds': self.rounds,
                'round_val_losses': self.round_val_losses, 'rounds_kept': self.rounds_kept,
                'rounds_seconds': round(self.rounds_seconds, 2),
                'rule': 'teacher = MLP + per-actuator Gaussian bumps (logit space), trained on '
                        'the real training split; labels = the mean of the teachers (seeds '
                        'apart); the surrogate trains on real + teacher-labelled skin-safe '
                        'random commands; kept only if its validation loss on real samples is '
                        'below the surrogate trained on them alone; then each born-again round '
                        'relabels the same commands with the kept student and trains a fresh '
                        'one, kept only while that validation loss falls'}
