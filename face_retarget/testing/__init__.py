"""Harness for the test suite, `face-retarget bench` and `face-retarget reliability`.

Starts the package's nodes as real processes on a private DDS domain, stops them with SIGINT
and checks their exits (`processes`), watches the graph from an in-process node and records its
topics (`observer`), sets parameters at run time (`parameters`), and waits for conditions,
never for a fixed time (`waiting`). There is no `ros2 launch` or `launch_testing` on a PyPI
install; this is the small part of them these tools need. The runtime (nodes, the live path,
the method) never imports it; the import-linter contract in setup.cfg says so.
"""

from face_retarget.testing.observer import (
    GraphObserver,
    Message,
    TopicRecorder,
    ros_context,
    spin_pause,
    spin_until,
    wait_for_subscribers,
)
from face_retarget.testing.parameters import ParameterClient
from face_retarget.testing.processes import (
    DomainLock,
    NodeProcess,
    assert_clean_exit,
    exit_problems,
    has_traceback,
    node_processes,
    ros_domain,
    ros_env,
)
from face_retarget.testing.waiting import Pacer, wait_until

__all__ = [
    'DomainLock', 'GraphObserver', 'Message', 'NodeProcess', 'Pacer', 'ParameterClient',
    'TopicRecorder',
    'assert_clean_exit', 'exit_problems', 'has_traceback', 'node_processes', 'ros_context',
    'ros_domain', 'ros_env', 'spin_pause', 'spin_until', 'wait_for_subscribers', 'wait_until',
]
