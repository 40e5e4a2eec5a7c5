"""The measurements behind `face-retarget bench` (BENCHMARKS.md).

- `solver`: batch-1 latency and throughput of the fast solver against the plain loop, the
  amortized methods, temporal warm starts on a human take (one process, one model);
- `end_to_end`: response time through the real ROS graph, nodes in separate processes;
- `live_face`: on the same graph, the moving face as a person sees it (motion to mimic,
  tracking, jitter) per driver setting and optimiser method; `live_report` its section;
- `report`: the Markdown report; `run`: all of it as one results dict.

Its modules are its public face; none is imported here, so that importing one does not
start ROS.
"""

__all__ = ['end_to_end', 'live_face', 'live_report', 'report', 'run', 'solver']
