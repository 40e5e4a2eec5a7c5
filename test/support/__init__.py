"""What the tests share besides fixtures: where things are, and the harness they use.

Node processes, domain ids, the in-process observer, topic recorders and the waits come from
`face_retarget.testing` (shared with the benchmarks and the reliability checks); they are
re-exported here. Tests reach the shared data through the `shared` fixture (conftest), which
fails clearly when it is missing; SHARED is where that fixture looks.
"""

from __future__ import annotations

import os
from pathlib import Path

from face_retarget.testing.observer import (
    TopicRecorder,
    ros_context,
    spin_pause,
    spin_until,
    wait_for_subscribers,
)
from face_retarget.testing.processes import (
    VENV_BIN,
    DomainLock,
    NodeProcess,
    assert_clean_exit,
    node_processes,
    ros_env,
)
from face_retarget.testing.waiting import Pacer, wait_until

SUPPORT = Path(__file__).resolve().parent
REPO = SUPPORT.parents[1]
# The workplace's read-only data (paper, human ARKit takes, Live Link packets) sits next to
# the checkout as ../shared; FACE_RETARGET_SHARED points elsewhere.
SHARED = Path(os.environ.get('FACE_RETARGET_SHARED', REPO.parent / 'shared')).resolve()
BAGS = REPO / 'bags'

__all__ = [
    'BAGS', 'REPO', 'SHARED', 'SUPPORT', 'VENV_BIN', 'DomainLock', 'NodeProcess', 'Pacer',
    'TopicRecorder', 'assert_clean_exit', 'node_processes', 'ros_context', 'ros_env',
    'spin_pause', 'spin_until', 'wait_for_subscribers', 'wait_until',
]
