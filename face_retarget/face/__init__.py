"""The robot and its faces: what a face is, and the seam every tool reaches one through.

- `arkit`: the 52 ARKit blendshapes in canonical order, mapping by name from other tools,
  calibration (raw minus a neutral) and the check every blendshape array passes;
- `robot`: the robot description (actuators, ranges, antagonistic pairs), the skin constraint
  and the paper's sampling rule;
- `sim`: the virtual face (a simulated Nikola seen through a simulated ARKit camera);
- `backend`: the face-backend protocol and the registry behind ``--face``;
- `paths`: where the package's robot descriptions and parameter files are installed.

numpy and PyYAML only: no torch, no ROS.
"""

from face_retarget.face.arkit import (
    ARKIT_NAMES,
    NUM_BLENDSHAPES,
    calibrate,
    checked_blendshapes,
    from_mapping,
    to_mapping,
)
from face_retarget.face.backend import (
    FaceBackend,
    FaceBackendError,
    observe_checked,
    register_face,
    registered_faces,
    resolve_face,
)
from face_retarget.face.paths import config_file
from face_retarget.face.robot import (
    Actuator,
    RobotDescription,
    RobotDescriptionError,
    load_robot,
    robot_from_dict,
    robot_from_yaml,
)
from face_retarget.face.sim import (
    SimParameterError,
    SimParameters,
    VirtualFace,
    load_sim_parameters,
    make_virtual_face,
    random_sim_parameters,
)

__all__ = [
    'ARKIT_NAMES', 'NUM_BLENDSHAPES', 'Actuator', 'FaceBackend', 'FaceBackendError',
    'RobotDescription', 'RobotDescriptionError', 'SimParameterError', 'SimParameters',
    'VirtualFace', 'calibrate', 'checked_blendshapes', 'config_file', 'from_mapping',
    'load_robot', 'load_sim_parameters', 'make_virtual_face', 'observe_checked',
    'random_sim_parameters', 'register_face', 'registered_faces', 'resolve_face',
    'robot_from_dict', 'robot_from_yaml', 'to_mapping',
]
