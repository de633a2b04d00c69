rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 5475102041
  files:
  - duration:
      nanoseconds: 5475102041
    message_count: 686
    path: pour_glass.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000016009070
  message_count: 686
  relative_file_paths:
  - pour_glass.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000016009070
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 343
    topic_metadata:
      name: /audio
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float32MultiArray
      type_description_hash: 
        RIHS01_0599f6f85b4bfca379873a0b4375a0aca022156bd2d7021275d116ed1fa8bfe0
  - message_count: 343
    topic_metadata:
      name: /sim/air_column
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Range
      type_description_hash: 
        RIHS01_b42b62562e93cbfe9d42b82fe5994dfa3d63d7d5c90a317981703f7388adff3a
  version: 9
