<?xml version="1.0"?>
<!--
  Planar two-link arm with geared joint motors moving in a vertical plane
  (Siciliano et al. 2009, Sec. 7.3.2; Faulwasser 2012, (5.21), Table 5.1).

  Conventions
  - The arm moves in the world x-z plane; gravity is -z (Drake's default).
  - Both joints rotate about the world -y axis, so a positive joint angle lifts
    the arm from +x towards +z; q = 0 is the arm stretched horizontally along +x.
  - Link lengths a1 = a2 = 1 m, centres of mass at 0.5 m from the joints,
    link masses 50 kg, link inertias about the centre of mass and parallel to
    the joint axis 9 and 11 kg m^2, a 5 kg motor stator fixed to link 1 at the
    elbow (a point mass), rotor inertias 0.01 and 0.0099 kg m^2 with gear
    ratio 100 (reflected inertias 100 and 99 kg m^2).
  - With these numbers the mass matrix is exactly B(q) of (5.21d) with
    b1 = 200, b2 = 50, b3 = 23.5, b4 = 25, b5 = 122.5, and the gravity torques
    are g(q) of (5.21f) with g1 = 80 * 9.81 = 784.8 and g2 = 25 * 9.81 = 245.25
    (the thesis rounds g2 to 245.3).
  - The frame `tool` sits at the tip of link 2: its position in the x-z plane is
    (cos q1 + cos(q1 + q2), sin q1 + sin(q1 + q2)).
  - The joints are continuous (no position limits); the effort and velocity
    limits record the bounds (5.22): |u| <= 4000 N m, |q'| <= 1.5 pi rad/s.
    MultibodyPlant does not enforce them in simulation.
-->
<robot name="two_link_arm" xmlns:drake="http://drake.mit.edu">
  <material name="steel">
    <color rgba="0.55 0.57 0.60 1"/>
  </material>
  <material name="orange">
    <color rgba="0.95 0.50 0.10 1"/>
  </material>
  <material name="blue">
    <color rgba="0.15 0.40 0.85 1"/>
  </material>
  <material name="dark">
    <color rgba="0.15 0.15 0.17 1"/>
  </material>

  <link name="base">
    <!-- Pedestal and shoulder motor housing: visual only, welded to the world. -->
    <visual name="pedestal">
      <origin xyz="0 -0.18 -1.1" rpy="0 0 0"/>
      <geometry>
        <box size="0.16 0.16 2.2"/>
      </geometry>
      <material name="steel"/>
    </visual>
    <visual name="shoulder_motor">
      <origin xyz="0 -0.12 0" rpy="1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.09" length="0.12"/>
      </geometry>
      <material name="dark"/>
    </visual>
  </link>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="50"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="9" iyz="0" izz="9"/>
    </inertial>
    <visual name="link1_beam">
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="1.0 0.08 0.10"/>
      </geometry>
      <material name="orange"/>
    </visual>
    <visual name="shoulder_hub">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.07" length="0.10"/>
      </geometry>
      <material name="orange"/>
    </visual>
  </link>

  <link name="elbow_stator">
    <!-- Stator of the elbow motor: a 5 kg point mass on link 1 at the elbow. -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual name="elbow_motor">
      <origin xyz="0 -0.09 0" rpy="1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.08" length="0.10"/>
      </geometry>
      <material name="dark"/>
    </visual>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="50"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="11" iyz="0" izz="11"/>
    </inertial>
    <visual name="link2_beam">
      <origin xyz="0.5 0.09 0" rpy="0 0 0"/>
      <geometry>
        <box size="1.0 0.08 0.10"/>
      </geometry>
      <material name="blue"/>
    </visual>
    <visual name="elbow_hub">
      <origin xyz="0 0.045 0" rpy="1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.07" length="0.19"/>
      </geometry>
      <material name="blue"/>
    </visual>
    <visual name="tool_tip">
      <origin xyz="1.0 0.09 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.06"/>
      </geometry>
      <material name="dark"/>
    </visual>
  </link>

  <joint name="base_weld" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <joint name="shoulder" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="4000" velocity="4.71238898038469"/>
  </joint>

  <joint name="elbow_stator_weld" type="fixed">
    <parent link="link1"/>
    <child link="elbow_stator"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>

  <joint name="elbow" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="4000" velocity="4.71238898038469"/>
  </joint>

  <transmission type="SimpleTransmission" name="shoulder_transmission">
    <joint name="shoulder"/>
    <actuator name="shoulder_motor">
      <drake:rotor_inertia value="0.01"/>
      <drake:gear_ratio value="100"/>
    </actuator>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>

  <transmission type="SimpleTransmission" name="elbow_transmission">
    <joint name="elbow"/>
    <actuator name="elbow_motor">
      <drake:rotor_inertia value="0.0099"/>
      <drake:gear_ratio value="100"/>
    </actuator>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>

  <frame name="tool" link="link2" xyz="1 0 0" rpy="0 0 0"/>
</robot>
