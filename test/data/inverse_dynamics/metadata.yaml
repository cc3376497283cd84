rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 2827756811
  starting_time:
    nanoseconds_since_epoch: 1797176954874458757
  message_count: 2194
  topics_with_message_count:
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: ''
    message_count: 700
  - topic_metadata:
      name: /effort_controller/commands
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: ''
    message_count: 788
  - topic_metadata:
      name: /motion_controller/joint_trajectory
      type: trajectory_msgs/msg/JointTrajectory
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: ''
    message_count: 1
  - topic_metadata:
      name: /motion_controller/reference
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: ''
    message_count: 705
  - topic_metadata:
      name: /parameter_events
      type: rcl_interfaces/msg/ParameterEvent
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204
    message_count: 0
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - inverse_dynamics_0.mcap
  files:
  - path: inverse_dynamics_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797176954874458757
    duration:
      nanoseconds: 2827756811
    message_count: 2194
  custom_data:
    robot: iiwa
    params_file: config/iiwa.yaml
    controller_args: -p controller:=inverse_dynamics
    controller: inverse_dynamics
    effort_limit: 300,300,300,300,300,300,300
  ros_distro: jazzy
