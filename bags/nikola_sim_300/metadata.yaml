rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    complete: 'true'
    face: sim
    robot_description: "name: nikola\nactuators:\n- name: brow_inner_raise_l\n  min:\
      \ 0.0\n  max: 255.0\n  rest: 0.0\n- name: brow_inner_raise_r\n  min: 0.0\n \
      \ max: 255.0\n  rest: 0.0\n- name: brow_outer_raise_l\n  min: 0.0\n  max: 255.0\n\
      \  rest: 0.0\n- name: brow_outer_raise_r\n  min: 0.0\n  max: 255.0\n  rest:\
      \ 0.0\n- name: brow_lower_l\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name:\
      \ brow_lower_r\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: upper_lid_open_l\n\
      \  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: upper_lid_open_r\n  min: 0.0\n\
      \  max: 255.0\n  rest: 0.0\n- name: upper_lid_close_l\n  min: 0.0\n  max: 255.0\n\
      \  rest: 0.0\n- name: upper_lid_close_r\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n\
      - name: lower_lid_raise_l\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: lower_lid_raise_r\n\
      \  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: cheek_raise_l\n  min: 0.0\n\
      \  max: 255.0\n  rest: 0.0\n- name: cheek_raise_r\n  min: 0.0\n  max: 255.0\n\
      \  rest: 0.0\n- name: nose_wrinkle_l\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n\
      - name: nose_wrinkle_r\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: lip_corner_pull_l\n\
      \  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: lip_corner_pull_r\n  min: 0.0\n\
      \  max: 255.0\n  rest: 0.0\n- name: lip_corner_depress_l\n  min: 0.0\n  max:\
      \ 255.0\n  rest: 0.0\n- name: lip_corner_depress_r\n  min: 0.0\n  max: 255.0\n\
      \  rest: 0.0\n- name: upper_lip_raise_l\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n\
      - name: upper_lip_raise_r\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: lower_lip_depress_l\n\
      \  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: lower_lip_depress_r\n  min:\
      \ 0.0\n  max: 255.0\n  rest: 0.0\n- name: lip_stretch_l\n  min: 0.0\n  max:\
      \ 255.0\n  rest: 0.0\n- name: lip_stretch_r\n  min: 0.0\n  max: 255.0\n  rest:\
      \ 0.0\n- name: lip_pucker\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: lip_press\n\
      \  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: jaw_open\n  min: 0.0\n  max:\
      \ 255.0\n  rest: 0.0\n- name: eyes_yaw\n  min: 0.0\n  max: 255.0\n  rest: 128.0\n\
      - name: tongue_out\n  min: 0.0\n  max: 255.0\n  rest: 0.0\n- name: neck_pitch\n\
      \  min: 0.0\n  max: 255.0\n  rest: 0.0\nantagonistic_pairs:\n- - brow_inner_raise_l\n\
      \  - brow_lower_l\n- - upper_lid_open_l\n  - upper_lid_close_l\n- - lip_corner_pull_l\n\
      \  - lip_corner_depress_l\n- - brow_inner_raise_r\n  - brow_lower_r\n- - upper_lid_open_r\n\
      \  - upper_lid_close_r\n- - lip_corner_pull_r\n  - lip_corner_depress_r\n- -\
      \ lip_pucker\n  - lip_stretch_l\n- - lip_pucker\n  - lip_stretch_r\nblendshapes:\
      \ arkit\nsettle_time: 1.0\n"
    robot_fingerprint: a9de79eb00fa013a
    robot_name: nikola
    samples_committed: '300'
    samples_requested: '300'
    sampling: uniform per actuator, one side of each antagonistic pair zeroed
    seed: '11'
  duration:
    nanoseconds: 314287985
  files:
  - duration:
      nanoseconds: 114287985
    message_count: 201
    path: nikola_sim_300_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797190633102994490
  - duration:
      nanoseconds: 99000000
    message_count: 200
    path: nikola_sim_300_1.mcap
    starting_time:
      nanoseconds_since_epoch: 1797190633218282475
  - duration:
      nanoseconds: 99000000
    message_count: 200
    path: nikola_sim_300_2.mcap
    starting_time:
      nanoseconds_since_epoch: 1797190633318282475
  message_count: 601
  relative_file_paths:
  - nikola_sim_300_0.mcap
  - nikola_sim_300_1.mcap
  - nikola_sim_300_2.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797190633102994490
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 300
    topic_metadata:
      name: commands/applied
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  - message_count: 300
    topic_metadata:
      name: blendshapes/observed
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  - message_count: 1
    topic_metadata:
      name: blendshapes/robot_default
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  version: 9
