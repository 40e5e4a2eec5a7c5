"""The retargeting graph on a real ROS 2 install: `ros2 launch face_retarget face_retarget.launch.py
model:=/path/model.pt`. Phone -> blendshape_ingest -> calibration -> optimiser -> safety_filter ->
nikola_driver (-> virtual_face when backend is sim), all under the namespace `face`, with
parameters from config/face_retarget_params.yaml. Nodes can be spread over machines: DDS
carries every hop (start the same executables elsewhere with the same namespace).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'face_retarget'
NAMESPACE = 'face'
# The executables this file starts (test_install_layout checks each exists in lib/face_retarget).
EXECUTABLES = ('blendshape_ingest', 'calibration', 'optimiser', 'safety_filter', 'nikola_driver',
               'virtual_face', 'face_view')
# Started only when the launch argument of the same name is true.
OPTIONAL = ('virtual_face', 'face_view')
PARAMS_FILE = 'face_retarget_params.yaml'


def generate_launch_description():
    """The live graph's nodes with the package's parameter file; `model:=` and `backend:=`."""
    params = os.path.join(get_package_share_directory(PACKAGE), 'config', PARAMS_FILE)
    model = LaunchConfiguration('model')
    backend = LaunchConfiguration('backend')
    protocol = LaunchConfiguration('protocol')
    overrides = {
        'blendshape_ingest': {'protocol': protocol},
        'optimiser': {'model': model},
        'nikola_driver': {'backend': backend},
        'face_view': {'model': model, 'port': LaunchConfiguration('face_view_port')},
    }
    nodes = [
        Node(package=PACKAGE, executable=name, name=name, namespace=NAMESPACE, output='screen',
             parameters=[params, overrides.get(name, {})],
             condition=IfCondition(LaunchConfiguration(name)) if name in OPTIONAL else None)
        for name in EXECUTABLES
    ]
    return LaunchDescription([
        DeclareLaunchArgument('model', description='model file from face-retarget train'),
        DeclareLaunchArgument('backend', default_value='sim', description='driver backend: sim or tcp'),
        DeclareLaunchArgument('protocol', default_value='tcp_json',
                              description='ingest protocol: tcp_json or livelink_udp'),
        DeclareLaunchArgument('virtual_face', default_value='true',
                              description='start the virtual face (no robot needed)'),
        DeclareLaunchArgument('face_view', default_value='false',
                              description='serve the live faces page (face_view) on loopback'),
        DeclareLaunchArgument('face_view_port', default_value='8080',
                              description='port of the face_view page'),
        *nodes,
    ])
