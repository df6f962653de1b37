rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 2980001000
  files:
  - duration:
      nanoseconds: 2980001000
    message_count: 360
    path: energy_bag_v0.mcap
    starting_time:
      nanoseconds_since_epoch: 1760000000000000000
  message_count: 360
  relative_file_paths:
  - energy_bag_v0.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1760000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 150
    topic_metadata:
      name: /biro/motor
      offered_qos_profiles: []
      serialization_format: cdr
      type: biro_interfaces/msg/MotorState
      type_description_hash: 
        RIHS01_3946e19ce423c04a0e9d3c4ed9254371f654ab81ed7fcdfbad49c8ca6ff374e0
  - message_count: 150
    topic_metadata:
      name: /biro/battery
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/BatteryState
      type_description_hash: 
        RIHS01_4bee5dfce981c98faa6828b868307a0a73f992ed0789f374ee96c8f840e69741
  - message_count: 30
    topic_metadata:
      name: /biro/elevation
      offered_qos_profiles: []
      serialization_format: cdr
      type: biro_interfaces/msg/ElevationEstimate
      type_description_hash: 
        RIHS01_76a354e1d70b8f9502babb673225750592741c53beac5b8b1bcdd76f870559ae
  - message_count: 30
    topic_metadata:
      name: /biro/energy
      offered_qos_profiles: []
      serialization_format: cdr
      type: biro_interfaces/msg/EnergyEstimate
      type_description_hash: 
        RIHS01_018bceee4128a7c29d07536eb80077c24a489e12563d591056ad01b1bb8d5df1
  version: 9
