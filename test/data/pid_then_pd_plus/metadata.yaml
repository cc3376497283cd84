rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 645029425
  starting_time:
    nanoseconds_since_epoch: 1797176959860236520
  message_count: 2100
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
    message_count: 699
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
    message_count: 699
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
    message_count: 1
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - pid_then_pd_plus_0.mcap
  files:
  - path: pid_then_pd_plus_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797176959860236520
    duration:
      nanoseconds: 645029425
    message_count: 2100
  custom_data:
    robot: iiwa
    params_file: config/iiwa.yaml
    controller_args: -p controller:=pid
    controller: pid
    effort_limit: 300,300,300,300,300,300,300
  ros_distro: jazzy
