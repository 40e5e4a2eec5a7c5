"""package.xml names every ROS package the code imports, so rosdep installs what a colcon
build of this package needs to run."""

from __future__ import annotations

import ast
import importlib.metadata
import xml.etree.ElementTree as ET

from support import REPO

# The launch file's imports: ROS packages, but not installed in this venv (no `ros2 launch`).
LAUNCH_PACKAGES = {'launch', 'launch_ros'}


def _imported_modules() -> dict[str, set[str]]:
    """Top-level module -> the files importing it, over face_retarget/ and launch/."""
    found: dict[str, set[str]] = {}
    files = [*(REPO / 'face_retarget').rglob('*.py'), *(REPO / 'launch').glob('*.py')]
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split('.')[0], set()).add(str(path.relative_to(REPO)))
    return found


def _ros_packages(modules: set[str]) -> set[str]:
    distributions = importlib.metadata.packages_distributions()
    return {m for m in modules
            if m in LAUNCH_PACKAGES
            or any(d.startswith('ros-') for d in distributions.get(m, ()))}


def test_package_xml_depends_on_every_ros_package_imported():
    imported = _imported_modules()
    ros = _ros_packages(set(imported))
    assert {'rclpy', 'std_msgs', 'std_srvs', 'rcl_interfaces', 'ament_index_python',
            'launch', 'launch_ros'} <= ros, 'the scan misses packages it must see'
    root = ET.parse(REPO / 'package.xml').getroot()
    declared = {e.text for tag in ('depend', 'exec_depend') for e in root.iter(tag)}
    missing = {name: sorted(imported[name]) for name in ros - declared}
    assert not missing, f'imported but not in package.xml: {missing}'
