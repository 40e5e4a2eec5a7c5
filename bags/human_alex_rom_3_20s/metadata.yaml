rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    format: live link face csv
    source: alex_rom_3.csv
  duration:
    nanoseconds: 19997300000
  files:
  - duration:
      nanoseconds: 19997300000
    message_count: 600
    path: human_alex_rom_3_20s_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 600
  relative_file_paths:
  - human_alex_rom_3_20s_0.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 600
    topic_metadata:
      name: blendshapes/raw
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  version: 9
