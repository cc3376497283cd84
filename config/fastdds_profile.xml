<?xml version="1.0" encoding="UTF-8"?>
<!--
  motion_control's Fast DDS profile. Its nodes (sim, controller, sim_and_controller) hand it to
  Fast DDS when the user has set no profile of their own (FASTRTPS_DEFAULT_PROFILES_FILE,
  FASTDDS_DEFAULT_PROFILES_FILE, DEFAULT_FASTRTPS_PROFILES.xml in the working directory,
  SKIP_DEFAULT_XML) and the RMW is Fast DDS's. ROS QoS (reliability, history, depth,
  durability, ...) still comes from the node's code: this sets only what ROS QoS cannot.

  nackSupressionDuration (Fast DDS default 0): how long after sending a sample a reliable
  writer ignores a reader's NACK of it. With 0, every sample sent to a reliable reader in
  another process arms a 0 s timer, so the writer's event thread wakes once per sample and
  reader and takes the writer's lock while the next publish waits for it (measured: the
  controller's command publish 2-4x slower). 5 ms, the writer's default NACK response delay,
  wakes it at most 200 times a second per reader. A NACK that comes within 5 ms of its sample
  is ignored; the reader repeats it at the writer's next heartbeat.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="motion_control_data_writer" is_default_profile="true">
    <times>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>5000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
