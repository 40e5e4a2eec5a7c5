# The paper's data collection through ROS: collector + nikola_driver + virtual_face (or a
# real robot and camera). Resumes an interrupted bag when started again with the same `out`.
# The collector's parameters are read-only except exit_when_done (docs/NODES.md).
/**/collector:
  ros__parameters:
    robot: ''
    out: collection_bag
    samples: 20000
    seed: 0
    settle_time: -1.0           # negative: the robot description's settle_time (1 s for Nikola)
    checkpoint_every: 100
    exit_when_done: true

/**/nikola_driver:
  ros__parameters:
    backend: sim
    watchdog_timeout: 5.0       # longer than settle_time: no easing to rest between samples

/**/virtual_face:
  ros__parameters:
    seed: 0
    camera_rate: 60.0
