"""face_retarget: retarget human facial expressions to a robot face (ROS 2 Jazzy package).

ROS-free packages by concern: `face` (robot descriptions, ARKit names, the virtual face, face
backends), `data` (bags, collection, datasets), `method` (surrogate, training, solver,
amortized, baselines), `evaluation` (metrics, closed loop, reports) and `live` (the live path's
calibration, smoothing, safety and links). Thin rclpy nodes in `nodes`, the `face-retarget`
tool in `cli`; `benchmarks` and `reliability` measure it, `testing` starts node graphs for
them and the tests. docs/ARCHITECTURE.md draws the layers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path

    from face_retarget.face.robot import RobotDescription
    from face_retarget.method.solver.retargeter import Retargeter

__version__ = '0.1.0'


def load_retargeter(
    path: str | Path, robot: RobotDescription | None = None, device: str = 'cpu'
) -> Retargeter:
    """Load a model file: `r.solve(targets)` maps (N, 52) calibrated targets to commands.

    Imported lazily so that `import face_retarget` does not pull in torch.
    """
    from face_retarget.method.solver.retargeter import load_retargeter as _load

    return _load(path, robot=robot, device=device)
