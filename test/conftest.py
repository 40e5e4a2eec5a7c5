"""Shared test fixtures: ROS domain isolation, the shared data, small models. Paths and the
process harness are in `support` (importable from every test: pytest's `pythonpath` is test/).

Markers (setup.cfg) say what a test needs beyond this process: `graph` (node processes
talking DDS), `process` (subprocesses: nodes, the CLI), `data` (the shared data in
FACE_RETARGET_SHARED). `make unit` runs the tests that need none of them. A test's markers and
its fixtures must agree; collection fails when they do not, so a marker cannot go stale.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from support import SHARED, DomainLock

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# A fixture that a test can only use with these markers.
FIXTURE_MARKERS = {'shared': 'data', 'ros_domain': 'process'}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    wrong = []
    for item in items:
        marks = {m.name for m in item.iter_markers()}
        fixtures = set(getattr(item, 'fixturenames', ()))
        wrong += [f'{item.nodeid}: uses `{fixture}` but is not marked {marker}'
                  for fixture, marker in FIXTURE_MARKERS.items()
                  if fixture in fixtures and marker not in marks]
        if 'graph' in marks and 'process' not in marks:
            wrong.append(f'{item.nodeid}: marked graph (node processes) but not process')
    if wrong:
        raise pytest.UsageError('markers and fixtures disagree:\n' + '\n'.join(wrong))


@pytest.fixture(scope='session')
def shared() -> Path:
    """The workplace's read-only data (paper, human ARKit takes, Live Link packets).

    A missing folder fails the test that needs it with one clear message (never a skip: a
    skipped test is a missing test); tests that do not read it run without it.
    """
    if not (SHARED / 'data' / 'human-arkit').is_dir():
        pytest.fail(
            f'shared data not found at {SHARED}: this test reads the human ARKit takes and Live '
            'Link packets from ../shared next to the checkout (or set FACE_RETARGET_SHARED)',
            pytrace=False)
    return SHARED


@pytest.fixture
def ros_domain():
    """A ROS domain id held for this test only."""
    lock = DomainLock()
    yield lock.domain_id
    lock.release()


@pytest.fixture(scope='session')
def robot():
    from face_retarget.face.robot import load_robot

    return load_robot()


@pytest.fixture(scope='session')
def trained_model(tmp_path_factory, robot):
    """A small surrogate of the virtual face, trained for a few seconds: a real model file."""
    import numpy as np
    import torch

    from face_retarget.data.collection import read_robot_default, sample_commands_at
    from face_retarget.face.arkit import calibrate
    from face_retarget.face.sim import make_virtual_face
    from face_retarget.method.model import ModelBundle, SurrogateMLP, save_model

    torch.manual_seed(0)
    torch.set_num_threads(1)  # two shared cores: threads only contend
    face = make_virtual_face(robot, seed=0)
    default = read_robot_default(face, robot)
    commands = sample_commands_at(robot, seed=1, start=0, count=4000)
    targets = calibrate(face.observe(commands), default)
    x = torch.as_tensor(robot.normalise(commands), dtype=torch.float32)
    y = torch.as_tensor(targets, dtype=torch.float32)
    model = SurrogateMLP(robot.num_actuators, hidden=64, depth=2)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(15):
        for idx in torch.randperm(len(x)).split(256):
            opt.zero_grad()
            torch.nn.functional.smooth_l1_loss(model(x[idx]), y[idx]).backward()
            opt.step()
    path = tmp_path_factory.mktemp('model') / 'virtual_nikola.pt'
    save_model(path, ModelBundle(model.eval(), robot, np.asarray(default)))
    return path
