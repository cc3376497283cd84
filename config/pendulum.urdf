<?xml version="1.0"?>
<!-- The seed's pendulum: a point mass m = 1 kg at the tip of a massless link of length l = 1 m,
     a revolute joint about y. theta = 0 hangs straight down, so m l^2 theta_dd + m g l sin(theta) = tau. -->
<robot name="pendulum">
  <!-- base and tip carry an explicit zero inertial: without one pybullet gives a link 1 kg and
       a unit inertia (its importer's default), which made the simulated pendulum 2 kg -->
  <link name="base">
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="pendulum_joint" type="revolute">
    <parent link="base"/>
    <child link="bob"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="50" lower="-6.2832" upper="6.2832" velocity="20"/>
  </joint>
  <link name="bob">
    <inertial>
      <origin xyz="0 0 -1.0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="bob"/>
    <child link="tip"/>
    <origin xyz="0 0 -1.0" rpy="0 0 0"/>
  </joint>
  <link name="tip">
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
</robot>
