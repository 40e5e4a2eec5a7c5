"""`ros2 run` on a real install: the package installed the way colcon does it.

colcon builds an ament_python package with setup.py and passes --install-scripts
<prefix>/lib/<package> on the command line (setuptools ignores setup.cfg's install_scripts in
a venv). Then it checks what `ros2 run` resolves (Jazzy: ament_index_python finds the prefix
on AMENT_PREFIX_PATH holding the package marker, then exactly one executable of that name
under <prefix>/lib/<package>, dot folders skipped), starts each node and stops it with SIGINT.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from support import BAGS, REPO, NodeProcess, assert_clean_exit, ros_context, ros_env, spin_until

pytestmark = [pytest.mark.process, pytest.mark.graph]

PACKAGE = 'face_retarget'


def _literal(path: Path, name: str):
    """A module-level constant of a Python file, read without running the file."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f'{path}: no {name}')


def _ros2_run_candidates(prefix: Path, executable: str) -> list[Path]:
    found = []
    for dirpath, dirnames, filenames in os.walk(prefix / 'lib' / PACKAGE):
        dirnames[:] = [d for d in dirnames if not d.startswith('.')]
        for filename in filenames:
            path = Path(dirpath) / filename
            if filename == executable and os.access(path, os.X_OK):
                found.append(path)
    return found


def test_colcon_style_install_runs_every_node(ros_domain, trained_model, tmp_path):
    prefix, build = tmp_path / 'install' / PACKAGE, tmp_path / 'build'
    build.mkdir(parents=True)
    subprocess.run(
        [sys.executable, 'setup.py', '-q', 'egg_info', '--egg-base', str(build),
         'build', '--build-base', str(build / 'build'),
         'install', '--prefix', str(prefix), '--install-scripts', str(prefix / 'lib' / PACKAGE),
         '--single-version-externally-managed', '--record', str(build / 'install.log')],
        cwd=REPO, check=True, capture_output=True, text=True)

    # What ros2 run finds.
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    package_xml = (prefix / 'share' / PACKAGE / 'package.xml').read_text()
    assert f'<name>{PACKAGE}</name>' in package_xml
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    old = os.environ.get('AMENT_PREFIX_PATH')
    os.environ['AMENT_PREFIX_PATH'] = str(prefix)
    try:
        assert Path(get_package_prefix(PACKAGE)) == prefix
        share = Path(get_package_share_directory(PACKAGE))
    finally:
        if old is None:
            del os.environ['AMENT_PREFIX_PATH']
        else:
            os.environ['AMENT_PREFIX_PATH'] = old
    nodes = _literal(REPO / 'setup.py', 'NODES')
    assert len(nodes) == 10
    executables = {}
    for name in nodes:
        found = _ros2_run_candidates(prefix, name)
        assert len(found) == 1, f'{name}: ros2 run needs exactly one executable, found {found}'
        executables[name] = found[0]

    # The launch file names only installed executables and parameter files.
    launch = share / 'launch' / 'face_retarget.launch.py'
    assert launch.is_file()
    for name in _literal(launch, 'EXECUTABLES'):
        assert name in executables
    params_file = share / 'config' / _literal(launch, 'PARAMS_FILE')
    for config in sorted((share / 'config').glob('*_params.yaml')):
        for key, section in yaml.safe_load(config.read_text()).items():
            assert key.startswith('/**/') and key[4:] in nodes, f'{config.name}: {key}'
            assert set(section) == {'ros__parameters'}

    # Start each node from the install (not the source tree) and stop it with SIGINT.
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env = ros_env(ros_domain, AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=str(site))
    origin = subprocess.run([sys.executable, '-c', 'import face_retarget; print(face_retarget.__file__)'],
                            env=env, cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    assert origin.startswith(str(site)), origin
    params = {
        'optimiser': {'model': str(trained_model), 'torch_threads': 1},
        'collector': {'out': str(tmp_path / 'collection'), 'samples': 5, 'exit_when_done': False},
        'bag_record': {'topics': ['blendshapes/raw'], 'out': str(tmp_path / 'recorded')},
        'bag_replay': {'bag': str(BAGS / 'human_alex_rom_3_12s'), 'exit_when_done': False},
        'blendshape_ingest': {'port': 0},
        'face_view': {'port': 0},
    }
    in_params_file = {'blendshape_ingest', 'calibration', 'optimiser', 'safety_filter',
                      'nikola_driver', 'virtual_face', 'face_view'}
    procs = []
    try:
        for name, path in executables.items():
            args = ['--params-file', str(params_file)] if name in in_params_file else []
            procs.append(NodeProcess(path, ros_domain, params.get(name), env=env, log_dir=tmp_path,
                                     extra_ros_args=args))
        with ros_context(ros_domain) as (node, executor):
            def all_up() -> bool:
                return set(nodes) <= {n for n, ns in node.get_node_names_and_namespaces()
                                      if ns == '/face'}
            up = spin_until(executor, all_up, 40, step=0.2)
            assert up, {p.name: p.output() for p in procs if p.proc.poll() is not None}
    finally:
        results = [(p.name, *p.stop()) for p in procs]
    for name, code, out in results:
        assert_clean_exit(name, code, out)
