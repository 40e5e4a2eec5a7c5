"""face_retarget: retarget human facial expressions to a robot face (ROS 2 Jazzy package).

The ROS-free core lives in `face_retarget.core`; rclpy nodes in `face_retarget.nodes`;
the `face-retarget` tool in `face_retarget.cli`.
"""

__version__ = '0.1.0'


def load_retargeter(path, robot=None, device='cpu'):
    """Load a model file: `r.solve(targets)` maps (N, 52) calibrated targets to commands.

    Imported lazily so that `import face_retarget` does not pull in torch.
    """
    from face_retarget.core.solver import load_retargeter as _load

    return _load(path, robot=robot, device=device)
