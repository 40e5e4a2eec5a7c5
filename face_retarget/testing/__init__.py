"""Harness for the test suite, `face-retarget bench` and `face-retarget reliability`.

Starts the package's nodes as real processes on a private DDS domain, stops them with SIGINT
and checks their exits (`processes`), and watches the graph from an in-process node
(`observer`). There is no `ros2 launch` or `launch_testing` on a PyPI install; this is the
small part of them these tools need. The runtime (nodes, the live path, the method) never
imports it; the import-linter contract in setup.cfg says so.
"""
