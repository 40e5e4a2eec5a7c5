"""ament_python package definition: the same file serves colcon and a plain pip venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'face_retarget'

# Node executables: name -> module. `ros2 run face_retarget NAME` finds them under
# lib/face_retarget (colcon), and a venv gets them in .venv/bin.
NODES = {
    'blendshape_ingest': 'face_retarget.nodes.blendshape_ingest',
    'calibration': 'face_retarget.nodes.calibration',
    'optimiser': 'face_retarget.nodes.optimiser',
    'safety_filter': 'face_retarget.nodes.safety_filter',
    'nikola_driver': 'face_retarget.nodes.nikola_driver',
    'virtual_face': 'face_retarget.nodes.virtual_face',
    'collector': 'face_retarget.nodes.collector',
    'bag_record': 'face_retarget.nodes.bags.record',
    'bag_replay': 'face_retarget.nodes.bags.replay',
    'face_view': 'face_retarget.nodes.face_view',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    package_data={PACKAGE: ['py.typed']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='face_retarget developers',
    maintainer_email='face-retarget@example.org',
    description='Retarget ARKit facial expressions to a humanoid robot face.',
    license='MIT',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'face-retarget = face_retarget.cli:main',
        ] + [f'{name} = {module}:main' for name, module in NODES.items()],
        # `--face NAME` backends (face_retarget.face.backend): the ROS side registers its own.
        'face_retarget.faces': [
            'ros = face_retarget.nodes.ros_face:RosFaceBackend',
        ],
    },
)
