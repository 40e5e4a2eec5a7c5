"""The reference solve (paper, III-C, eqs. 6-8): plain `torch.optim.Adam` on normalised commands.

For each target independently, minimise the weighted mean absolute distance between
Hardsigmoid(MLP(x~)) and the target over the robot's blendshapes. The batch loss is the *sum*
of per-target losses, so each target's gradient is its own and a batch solves N independent
problems. This is the yardstick the fast kernels (`solver.fast`) must match.
"""

from __future__ import annotations

import torch

from face_retarget.method.solver.settings import DEFAULT_LR, DEFAULT_STEPS, PROJECTIONS


def adam_solve(
    surrogate: torch.nn.Module,
    targets: torch.Tensor,
    x0: torch.Tensor,
    *,
    steps: int = DEFAULT_STEPS,
    lr: float = DEFAULT_LR,
    projection: str = 'final',
    blendshape_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Optimise normalised commands x (N, C) from x0 so surrogate(x) approaches targets (N, B).

    `projection='final'` clips to [-1, 1] only at the end (the paper); `'step'` clamps after
    every step. `blendshape_mask` (B,) of 0/1 restricts the distance to the robot's shapes.
    Deterministic: no randomness inside.
    """
    if projection not in PROJECTIONS:
        raise ValueError(f'projection must be one of {PROJECTIONS}, got {projection!r}')
    x = x0.detach().clone().requires_grad_(True)
    targets = targets.detach()
    if blendshape_mask is None:
        weight = torch.full((targets.shape[1],), 1.0 / targets.shape[1], dtype=targets.dtype,
                            device=targets.device)
    else:
        weight = blendshape_mask.to(targets.dtype) / blendshape_mask.sum()
    optimiser = torch.optim.Adam([x], lr=lr)
    for _ in range(steps):
        optimiser.zero_grad(set_to_none=True)
        loss = ((surrogate(x) - targets).abs() * weight).sum()
        loss.backward()
        optimiser.step()
        if projection == 'step':
            with torch.no_grad():
                x.clamp_(-1.0, 1.0)
    return x.detach().clamp(-1.0, 1.0)


class HeldActuators(torch.nn.Module):
    """The surrogate with, per target, some actuators held at their min (x~ = -1).

    Where `keep` is False the surrogate sees -1 and, through torch.where, that entry gets no
    gradient: adam_solve on this module is the reference for the skin-aware phase.
    """

    def __init__(self, surrogate: torch.nn.Module, keep: torch.Tensor) -> None:
        super().__init__()
        self.surrogate = surrogate
        self.keep = keep

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The surrogate's prediction with the held actuators at -1."""
        y: torch.Tensor = self.surrogate(torch.where(self.keep, x, torch.full_like(x, -1.0)))
        return y
