"""ament_python package definition: the same file serves colcon and a plain pip venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'face_retarget'

# Node executables: name -> module. `ros2 run face_retarget NAME` finds them under
# lib/face_retarget (colcon), and a venv gets them in .venv/bin.
NODES = {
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
    },
)
