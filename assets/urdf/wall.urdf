<?xml version="1.0"?>
<!--
  Rubber-covered aluminium wall (teleop_gym). A fixed box: 0.04 m thick (x), 0.8 m long (y),
  0.3 m high (z). The <contact> values model the rubber cover: the normal force is
  stiffness x penetration (5000 N/m, i.e. 10 N at 2 mm) plus damping x penetration rate.
  They are set on the wall only: PyBullet puts the stiffnesses of two bodies in series.
  sim.py overrides both from its configuration.
-->
<robot name="wall">
  <link name="wall">
    <contact>
      <lateral_friction value="0.8"/>
      <stiffness value="5000"/>
      <damping value="50"/>
    </contact>
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <geometry><box size="0.04 0.8 0.3"/></geometry>
      <material name="rubber"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <collision>
      <geometry><box size="0.04 0.8 0.3"/></geometry>
    </collision>
  </link>
</robot>
