rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    complete: 'true'
    face: ros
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
    samples_committed: '400'
    samples_requested: '400'
    sampling: uniform per actuator, one side of each antagonistic pair zeroed
    seed: '7'
  duration:
    nanoseconds: 27168210218
  files:
  - duration:
      nanoseconds: 6878611483
    message_count: 201
    path: collection_virtual_nikola_400_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797191123736005800
  - duration:
      nanoseconds: 99000000
    message_count: 200
    path: collection_virtual_nikola_400_1.mcap
    starting_time:
      nanoseconds_since_epoch: 1797191137347085840
  - duration:
      nanoseconds: 99000000
    message_count: 200
    path: collection_virtual_nikola_400_2.mcap
    starting_time:
      nanoseconds_since_epoch: 1797191144046469031
  - duration:
      nanoseconds: 99000000
    message_count: 200
    path: collection_virtual_nikola_400_3.mcap
    starting_time:
      nanoseconds_since_epoch: 1797191150805216018
  message_count: 801
  relative_file_paths:
  - collection_virtual_nikola_400_0.mcap
  - collection_virtual_nikola_400_1.mcap
  - collection_virtual_nikola_400_2.mcap
  - collection_virtual_nikola_400_3.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797191123736005800
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 400
    topic_metadata:
      name: commands/applied
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  - message_count: 400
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
