<?xml version="1.0"?>
<!-- swarmlift quadrotor: 650 mm X-frame, one rigid base link (sim/rotors.py and sim/aero.py add
     rotor thrust, yaw torque and drag as external forces; the rotors are not separate links).
     Mass and inertia MUST equal urdf/quadrotor.yaml (sim/bodies.py checks at load; PyBullet is
     told to use this inertia, not one computed from the collision box).
     Collision: one box = body + arms envelope (0.46 x 0.46 m) down to the landing-gear feet
     0.16 m below the centre of mass. Prop-tip envelope (collision_radius_m in the yaml) is used
     only for robot-robot proximity counting, not for contacts. -->
<robot name="quadrotor">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.6"/>
      <inertia ixx="0.060" ixy="0" ixz="0" iyy="0.060" iyz="0" izz="0.110"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.46 0.46 0.24"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.20 0.20 0.08"/></geometry>
      <material name="grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0.785398"/>
      <geometry><box size="0.65 0.03 0.02"/></geometry>
      <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 -0.785398"/>
      <geometry><box size="0.65 0.03 0.02"/></geometry>
      <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.2298 -0.2298 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.19" length="0.005"/></geometry>
      <material name="prop"><color rgba="0.8 0.2 0.2 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.2298 0.2298 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.19" length="0.005"/></geometry>
      <material name="prop"><color rgba="0.8 0.2 0.2 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="0.2298 0.2298 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.19" length="0.005"/></geometry>
      <material name="prop2"><color rgba="0.2 0.2 0.8 0.5"/></material>
    </visual>
    <visual>
      <origin xyz="-0.2298 -0.2298 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.19" length="0.005"/></geometry>
      <material name="prop2"><color rgba="0.2 0.2 0.8 0.5"/></material>
    </visual>
  </link>
</robot>
