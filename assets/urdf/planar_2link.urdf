<?xml version="1.0"?>
<!--
  Planar, direct-drive 2-link revolute arm (teleop_gym).
  Joint axes are vertical (z), links move in the horizontal plane, so gravity does no
  work on the joints, as in the experimental setup of the predictive PD paper.
  Parameters (see assets/urdf/README.md):
    link1: l1 = 0.30 m, m1 = 2.0 kg (aluminium link + elbow motor stator), lc1 = 0.15 m,
           Izz1 = 0.035 kg m^2 about its COM (includes the joint-1 rotor)
    link2: l2 = 0.25 m (joint 2 to tip centre), m2 = 0.7 kg, lc2 = 0.12 m,
           Izz2 = 0.008 kg m^2 about its COM (includes the joint-2 rotor)
    tip:   aluminium sphere, r = 0.02 m, m = 0.1 kg, rigidly fixed at the end of link 2;
           it is the only body with a collision shape, so contact forces act at the tip.
  Inertias must be loaded with URDF_USE_INERTIA_FROM_FILE.
-->
<robot name="planar_2link">
  <link name="base">
    <inertial>
      <!-- fixed base: its mass never enters the joint dynamics -->
      <mass value="3.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7" upper="2.7" effort="40" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.15 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.035" iyz="0" izz="0.035"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0"/>
      <geometry><box size="0.30 0.04 0.03"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.30 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="20" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.12 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/>
    </inertial>
    <visual>
      <origin xyz="0.125 0 0"/>
      <geometry><box size="0.25 0.03 0.025"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>

  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.25 0 0"/>
  </joint>

  <link name="tip">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="1.6e-5" ixy="0" ixz="0" iyy="1.6e-5" iyz="0" izz="1.6e-5"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="steel"><color rgba="0.8 0.8 0.8 1"/></material>
    </visual>
    <collision>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
</robot>
