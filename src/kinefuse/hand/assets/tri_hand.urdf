<?xml version="1.0"?>
<!-- Tri hand: a three-fingered test hand (3 revolute joints per finger: one
     ab/adduction, two flexion) with a different layout from the KineFuse hand: fingers 120 degrees apart on a 0.04 m circle
     around the palm z axis, all flexing toward the axis. Palm frame: origin at the palm centre, +z along
     the fingers. Used to check that nothing assumes four fingers or sixteen joints. -->
<robot name="tri_hand">
  <mujoco>
    <compiler discardvisual="false" fusestatic="false" balanceinertia="true"/>
  </mujoco>
  <material name="black"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="white"><color rgba="0.9 0.9 0.9 1"/></material>
  <material name="grey"><color rgba="0.45 0.45 0.48 1"/></material>
  <link name="palm">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="2.2500e-04" ixy="0" ixz="0" iyy="2.2500e-04" iyz="0" izz="4.0500e-04"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.09 0.09 0.03"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.09 0.09 0.03"/></geometry>
    </collision>
  </link>
  <joint name="f0_j0" type="revolute">
    <parent link="palm"/>
    <child link="f0_l0"/>
    <origin xyz="0.04 0 0.015" rpy="0 0 3.14159265359"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f0_l0">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="2.0400e-06" ixy="0" ixz="0" iyy="2.0400e-06" iyz="0" izz="1.0800e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.03"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.03"/></geometry>
    </collision>
  </link>
  <joint name="f0_j1" type="revolute">
    <parent link="f0_l0"/>
    <child link="f0_l1"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="1.5" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f0_l1">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.8300e-06" ixy="0" ixz="0" iyy="7.8300e-06" iyz="0" izz="2.1600e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.045"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.045"/></geometry>
    </collision>
  </link>
  <joint name="f0_j2" type="revolute">
    <parent link="f0_l1"/>
    <child link="f0_l2"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="1.6" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f0_l2">
    <inertial>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="3.2271e-06" ixy="0" ixz="0" iyy="3.2271e-06" iyz="0" izz="1.3500e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.035"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.035"/></geometry>
    </collision>
  </link>
  <joint name="f0_tipj" type="fixed">
    <parent link="f0_l2"/>
    <child link="f0_tip"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <link name="f0_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="4.0000e-07" ixy="0" ixz="0" iyy="4.0000e-07" iyz="0" izz="4.0000e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
  <joint name="f1_j0" type="revolute">
    <parent link="palm"/>
    <child link="f1_l0"/>
    <origin xyz="-0.02 0.0346410161514 0.015" rpy="0 0 5.23598775598"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f1_l0">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="2.0400e-06" ixy="0" ixz="0" iyy="2.0400e-06" iyz="0" izz="1.0800e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.03"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.03"/></geometry>
    </collision>
  </link>
  <joint name="f1_j1" type="revolute">
    <parent link="f1_l0"/>
    <child link="f1_l1"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="1.5" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f1_l1">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.8300e-06" ixy="0" ixz="0" iyy="7.8300e-06" iyz="0" izz="2.1600e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.045"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.045"/></geometry>
    </collision>
  </link>
  <joint name="f1_j2" type="revolute">
    <parent link="f1_l1"/>
    <child link="f1_l2"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="1.6" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f1_l2">
    <inertial>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="3.2271e-06" ixy="0" ixz="0" iyy="3.2271e-06" iyz="0" izz="1.3500e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.035"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.035"/></geometry>
    </collision>
  </link>
  <joint name="f1_tipj" type="fixed">
    <parent link="f1_l2"/>
    <child link="f1_tip"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <link name="f1_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="4.0000e-07" ixy="0" ixz="0" iyy="4.0000e-07" iyz="0" izz="4.0000e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
  <joint name="f2_j0" type="revolute">
    <parent link="palm"/>
    <child link="f2_l0"/>
    <origin xyz="-0.02 -0.0346410161514 0.015" rpy="0 0 7.33038285838"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f2_l0">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="2.0400e-06" ixy="0" ixz="0" iyy="2.0400e-06" iyz="0" izz="1.0800e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.03"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.03"/></geometry>
    </collision>
  </link>
  <joint name="f2_j1" type="revolute">
    <parent link="f2_l0"/>
    <child link="f2_l1"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="1.5" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f2_l1">
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="7.8300e-06" ixy="0" ixz="0" iyy="7.8300e-06" iyz="0" izz="2.1600e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.045"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.045"/></geometry>
    </collision>
  </link>
  <joint name="f2_j2" type="revolute">
    <parent link="f2_l1"/>
    <child link="f2_l2"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="1.6" effort="0.5" velocity="5"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="f2_l2">
    <inertial>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="3.2271e-06" ixy="0" ixz="0" iyy="3.2271e-06" iyz="0" izz="1.3500e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.035"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.018 0.018 0.035"/></geometry>
    </collision>
  </link>
  <joint name="f2_tipj" type="fixed">
    <parent link="f2_l2"/>
    <child link="f2_tip"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <link name="f2_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="4.0000e-07" ixy="0" ixz="0" iyy="4.0000e-07" iyz="0" izz="4.0000e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
</robot>
