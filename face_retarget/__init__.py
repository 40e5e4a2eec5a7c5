"""face_retarget: retarget human facial expressions to a robot face (ROS 2 Jazzy package).

The ROS-free core lives in `face_retarget.core`; rclpy nodes in `face_retarget.nodes`;
the `face-retarget` tool in `face_retarget.cli`.
"""

__version__ = '0.1.0'
