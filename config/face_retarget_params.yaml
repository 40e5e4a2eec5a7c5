# Parameters of the face_retarget nodes (ros__parameters), for `ros2 run ... --params-file` and
# launch/face_retarget.launch.py. The nodes run under the namespace `face`; `/**` matches them
# under any namespace. Every parameter is declared with a descriptor: `ros2 param describe`.
# Sockets, protocols, backends, robot files and models are read-only; the limits, rates,
# smoothing and solver steps take effect when set at run time (docs/NODES.md, "Parameters at
# run time", lists which).
/**/blendshape_ingest:
  ros__parameters:
    protocol: tcp_json          # or livelink_udp (Live Link Face, default port 11111)
    host: 127.0.0.1             # 0.0.0.0 to accept phones on the network
    port: 5005
    allowed_clients: ['']       # IPs or CIDR networks; [''] allows everyone
    max_frame_bytes: 16384
    answer_wait: 0.05           # tcp_json: wait this long for the commands of a frame
    max_clients: 8              # when full, a new client evicts the quietest non-streaming one
    client_timeout: 5.0         # tcp_json: drop a client that completes no line for this long
    first_frame_timeout: 3.0    # tcp_json: drop a connection without a valid frame by then
    partial_line_timeout: 2.0   # tcp_json: drop a client that leaves a line unfinished this long
    token_file: ''              # tcp_json: a file with the shared token (or FACE_RETARGET_TOKEN)
    robot: ''                   # '' = the package's config/nikola.yaml (checks answered commands)

/**/calibration:
  ros__parameters:
    frames: 10                  # the paper: 10 frames at 0.1 s intervals
    interval: 0.1
    max_variance: 0.002
    frame_timeout: 0.5
    auto_neutral: false         # true: follow the neutral without a calibrate call

/**/optimiser:
  ros__parameters:
    model: ''                   # required: a model file from `face-retarget train`
    robot: ''                   # '' = the package's config/nikola.yaml
    method: auto                # amortized_refine when the model has the network, else adam
    steps: 200
    warm_steps: 50
    warm_threshold: 0.05
    warm_start: best            # warm and default start, the better kept (paper: warm alone)

/**/safety_filter:
  ros__parameters:
    robot: ''
    max_step: 0.0               # actuator units per message; 0 = no rate limit

/**/nikola_driver:
  ros__parameters:
    robot: ''
    backend: sim                # or tcp: the robot controller (see docs/NODES.md)
    host: 127.0.0.1
    port: 7000
    reconnect_max: 5.0
    control_rate: 60.0          # setpoints per second (the paper: 20)
    smoothing: first_order      # in time: first_order, critically_damped, one_euro; or paper
    time_constant: 0.015        # s (first_order: 90% of a step in 35 ms)
    lead: 0.030                 # s, prediction: y + lead y' (2 time constants: the lag undone, one predicted)
    one_euro_beta: 2.0
    ema_alpha: 0.5              # smoothing paper only: EMA weight, then
    interpolation_steps: 4      # 4 interpolation steps per message
    watchdog_timeout: 1.0
    rest_speed: 200.0

/**/virtual_face:
  ros__parameters:
    robot: ''
    sim_parameters: ''
    seed: 0
    camera_rate: 60.0

/**/face_view:
  ros__parameters:
    host: 127.0.0.1
    port: 8080
    max_clients: 4
    refresh_rate: 20.0
    window: 5.0
    robot: ''
    model: ''
    rest_frames: 10
