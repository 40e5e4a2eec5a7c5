"""Reliability checks of the whole ROS graph, every node a real process.

- `running`: the graph started (ingest, calibration, optimiser, safety_filter, nikola_driver,
  virtual_face, face_view), a phone streaming to it over tcp_json, calibration;
- `hostile`: hostile Float32MultiArray contents for each topic, generated from a seed;
- `fuzz`: the `dds_fuzz` check, strangers publishing on every subscribed topic;
- `soak`: the `soak` check, a human take at 60 Hz for N minutes.
"""

__all__: list[str] = []
