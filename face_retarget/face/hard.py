"""The 'hard' virtual face (`--face sim-hard`): the mechanisms the paper blames for the
inverse network's failure (V-A), added to a robot's own virtual face.

The paper found that "some [actuators] do not affect facial blendshape values", so a network
predicting commands from blendshapes is asked to predict noise, and that each trained inverse
model "has its own bias" and makes unnatural faces. The default virtual Nikola has only two
invisible actuators (tongue, neck); this preset, derived deterministically from the robot's
own parameters (`config/<robot>_sim.yaml`, else the seeded random face), adds:

- weak actuators: every fifth visible actuator (from the second) keeps only WEAK_FACTOR of
  its drives, barely above the camera noise;
- redundant actuators: every fifth visible actuator (from the fourth) gets a partner (the
  next free visible actuator that is not its antagonist) whose drives become mostly a copy of
  its own, as an upper and a lower cheek part moving the same shapes;
- saturation: every response curves SATURATION_CURVATURE times as steeply and every remaining
  drive is SATURATION_GAIN times stronger, so the read-out saturates early.

The default face (`--face sim`) is unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from face_retarget.face.robot import RobotDescription
from face_retarget.face.sim import (
    SimParameters,
    VirtualFace,
    load_sim_parameters,
    random_sim_parameters,
    sim_parameters_path,
)

WEAK_FACTOR = 0.06
STRIDE = 5                      # one in five visible actuators gets each mechanism
REDUNDANT_SHARE = 0.85          # of the partner's drives that copy its twin's
SATURATION_CURVATURE = 2.5
SATURATION_GAIN = 1.4


@dataclasses.dataclass(frozen=True)
class HardFace:
    """The preset's parameters and which actuators got which mechanism (names)."""

    params: SimParameters
    weak: tuple[str, ...]
    redundant: tuple[tuple[str, str], ...]
    invisible: tuple[str, ...]

    def describe(self) -> str:
        """One paragraph for reports."""
        pairs = ', '.join(f'{a} ~ {b}' for a, b in self.redundant)
        return (f'weak actuators (drives x{WEAK_FACTOR:g}): {", ".join(self.weak)}; redundant '
                f'pairs ({REDUNDANT_SHARE:.0%} of the partner copies its twin): {pairs}; '
                f'saturation: curvature x{SATURATION_CURVATURE:g}, drives x{SATURATION_GAIN:g}; '
                f'invisible as in the default face: {", ".join(self.invisible) or "none"}')


def hard_face(robot: RobotDescription, base: SimParameters) -> HardFace:
    """The hard preset of `base` (a robot's virtual-face parameters)."""
    w, wb = base.weights.copy(), base.weights_below.copy()
    drive = np.abs(w).sum(axis=1) + np.abs(wb).sum(axis=1)
    visible = [int(k) for k in np.flatnonzero(drive > 0)]
    names = robot.actuator_names
    antagonist = dict(robot.antagonistic_pairs) | {j: i for i, j in robot.antagonistic_pairs}
    weak = visible[1::STRIDE]
    w[weak] *= WEAK_FACTOR
    wb[weak] *= WEAK_FACTOR
    used = set(weak)
    pairs = []
    for twin in visible[3::STRIDE]:
        if twin in used:
            continue
        used.add(twin)
        later = visible[visible.index(twin) + 1:] + visible[:visible.index(twin)]
        partner = next((k for k in later if k not in used and antagonist.get(twin) != k), None)
        if partner is None:
            continue
        used.add(partner)
        w[partner] = REDUNDANT_SHARE * w[twin] + (1 - REDUNDANT_SHARE) * w[partner]
        wb[partner] = REDUNDANT_SHARE * wb[twin] + (1 - REDUNDANT_SHARE) * wb[partner]
        pairs.append((names[twin], names[partner]))
    strong = [k for k in range(robot.num_actuators) if k not in weak]
    w[strong] *= SATURATION_GAIN
    wb[strong] *= SATURATION_GAIN
    params = dataclasses.replace(base, weights=w, weights_below=wb,
                                 curvature=base.curvature * SATURATION_CURVATURE)
    invisible = tuple(names[k] for k in np.flatnonzero(drive == 0))
    return HardFace(params, tuple(names[k] for k in weak), tuple(pairs), invisible)


def make_hard_face(robot: RobotDescription, seed: int = 0) -> VirtualFace:
    """`--face sim-hard`: the robot's virtual face with the hard preset applied."""
    path = sim_parameters_path(robot)
    base = load_sim_parameters(path, robot) if path else random_sim_parameters(robot, seed=seed)
    return VirtualFace(robot, hard_face(robot, base).params, seed=seed)
