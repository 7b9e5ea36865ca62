<?xml version="1.0"?>
<!-- KineFuse hand: 16-DoF four-fingered hand with Allegro Hand v3 class dimensions and joint limits.
     Palm frame: origin at the centre of the palm box; +z along the fingers (wrist -> fingertips);
     +x is the palm normal on the GRASP SIDE (fingers flex toward +x, the object sits at +x);
     +y = z cross x, from the ring finger (-y) to the index finger (+y); the thumb is on the +y side.
     Finger link lengths (joint to joint, m): base 0.0164, proximal 0.054, middle 0.0384,
     distal 0.0267 (joint 3 to the fingertip sphere centre); fingertip sphere radius 0.012;
     finger bases 0.0435 apart on the top face of the palm (z = +0.05).
     Generated once; edit this file directly. -->
<robot name="kinefuse_hand">
  <mujoco>
    <compiler discardvisual="false" fusestatic="false" balanceinertia="true"/>
  </mujoco>
  <material name="black"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="white"><color rgba="0.9 0.9 0.9 1"/></material>
  <material name="grey"><color rgba="0.45 0.45 0.48 1"/></material>
  <link name="palm">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="7.3667e-04" ixy="0" ixz="0" iyy="3.8667e-04" iyz="0" izz="4.5667e-04"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.04 0.11 0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.04 0.11 0.1"/></geometry>
    </collision>
  </link>
  <joint name="index_joint_0" type="revolute">
    <parent link="palm"/>
    <child link="index_link_0"/>
    <origin xyz="0 0.0435 0.05" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.47" upper="0.47" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="index_link_0">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="6.4768e-07" ixy="0" ixz="0" iyy="6.4768e-07" iyz="0" izz="7.6192e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0164"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0164"/></geometry>
    </collision>
  </link>
  <joint name="index_joint_1" type="revolute">
    <parent link="index_link_0"/>
    <child link="index_link_1"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="index_link_1">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.7876e-05" ixy="0" ixz="0" iyy="1.7876e-05" iyz="0" izz="4.1617e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.054"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.054"/></geometry>
    </collision>
  </link>
  <joint name="index_joint_2" type="revolute">
    <parent link="index_link_1"/>
    <child link="index_link_2"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="index_link_2">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="5.4987e-06" ixy="0" ixz="0" iyy="5.4987e-06" iyz="0" izz="2.2729e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0384"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0384"/></geometry>
    </collision>
  </link>
  <joint name="index_joint_3" type="revolute">
    <parent link="index_link_2"/>
    <child link="index_link_3"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="index_link_3">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="8.7764e-07" ixy="0" ixz="0" iyy="8.7764e-07" iyz="0" izz="6.1466e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0267"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0267"/></geometry>
    </collision>
  </link>
  <joint name="index_tip_joint" type="fixed">
    <parent link="index_link_3"/>
    <child link="index_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="index_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="middle_joint_0" type="revolute">
    <parent link="palm"/>
    <child link="middle_link_0"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.47" upper="0.47" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="middle_link_0">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="6.4768e-07" ixy="0" ixz="0" iyy="6.4768e-07" iyz="0" izz="7.6192e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0164"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0164"/></geometry>
    </collision>
  </link>
  <joint name="middle_joint_1" type="revolute">
    <parent link="middle_link_0"/>
    <child link="middle_link_1"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="middle_link_1">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.7876e-05" ixy="0" ixz="0" iyy="1.7876e-05" iyz="0" izz="4.1617e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.054"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.054"/></geometry>
    </collision>
  </link>
  <joint name="middle_joint_2" type="revolute">
    <parent link="middle_link_1"/>
    <child link="middle_link_2"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="middle_link_2">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="5.4987e-06" ixy="0" ixz="0" iyy="5.4987e-06" iyz="0" izz="2.2729e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0384"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0384"/></geometry>
    </collision>
  </link>
  <joint name="middle_joint_3" type="revolute">
    <parent link="middle_link_2"/>
    <child link="middle_link_3"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="middle_link_3">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="8.7764e-07" ixy="0" ixz="0" iyy="8.7764e-07" iyz="0" izz="6.1466e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0267"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0267"/></geometry>
    </collision>
  </link>
  <joint name="middle_tip_joint" type="fixed">
    <parent link="middle_link_3"/>
    <child link="middle_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="middle_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="ring_joint_0" type="revolute">
    <parent link="palm"/>
    <child link="ring_link_0"/>
    <origin xyz="0 -0.0435 0.05" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.47" upper="0.47" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ring_link_0">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="6.4768e-07" ixy="0" ixz="0" iyy="6.4768e-07" iyz="0" izz="7.6192e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0164"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0164"/></geometry>
    </collision>
  </link>
  <joint name="ring_joint_1" type="revolute">
    <parent link="ring_link_0"/>
    <child link="ring_link_1"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ring_link_1">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.7876e-05" ixy="0" ixz="0" iyy="1.7876e-05" iyz="0" izz="4.1617e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.054"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.054"/></geometry>
    </collision>
  </link>
  <joint name="ring_joint_2" type="revolute">
    <parent link="ring_link_1"/>
    <child link="ring_link_2"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ring_link_2">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="5.4987e-06" ixy="0" ixz="0" iyy="5.4987e-06" iyz="0" izz="2.2729e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0384"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0384"/></geometry>
    </collision>
  </link>
  <joint name="ring_joint_3" type="revolute">
    <parent link="ring_link_2"/>
    <child link="ring_link_3"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ring_link_3">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="8.7764e-07" ixy="0" ixz="0" iyy="8.7764e-07" iyz="0" izz="6.1466e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0267"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0267"/></geometry>
    </collision>
  </link>
  <joint name="ring_tip_joint" type="fixed">
    <parent link="ring_link_3"/>
    <child link="ring_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="ring_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="thumb_joint_0" type="revolute">
    <parent link="palm"/>
    <child link="thumb_link_0"/>
    <origin xyz="0.015 0.035 -0.03" rpy="-1.57079632679 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.263" upper="1.396" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="thumb_link_0">
    <inertial>
      <origin xyz="0 0 0.01385" rpy="0 0 0"/>
      <mass value="0.0176"/>
      <inertia ixx="1.6888e-06" ixy="0" ixz="0" iyy="1.6888e-06" iyz="0" izz="1.1269e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01385" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0277"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01385" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0277"/></geometry>
    </collision>
  </link>
  <joint name="thumb_joint_1" type="revolute">
    <parent link="thumb_link_0"/>
    <child link="thumb_link_1"/>
    <origin xyz="0 0 0.0277" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.105" upper="1.163" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="thumb_link_1">
    <inertial>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="6.9164e-07" ixy="0" ixz="0" iyy="6.9164e-07" iyz="0" izz="7.6192e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0177"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0177"/></geometry>
    </collision>
  </link>
  <joint name="thumb_joint_2" type="revolute">
    <parent link="thumb_link_1"/>
    <child link="thumb_link_2"/>
    <origin xyz="0 0 0.0177" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.189" upper="1.644" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="thumb_link_2">
    <inertial>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <mass value="0.038"/>
      <inertia ixx="9.5827e-06" ixy="0" ixz="0" iyy="9.5827e-06" iyz="0" izz="2.4330e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0514"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0514"/></geometry>
    </collision>
  </link>
  <joint name="thumb_joint_3" type="revolute">
    <parent link="thumb_link_2"/>
    <child link="thumb_link_3"/>
    <origin xyz="0 0 0.0514" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.162" upper="1.719" effort="0.7" velocity="6.28"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="thumb_link_3">
    <inertial>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <mass value="0.0388"/>
      <inertia ixx="7.0275e-06" ixy="0" ixz="0" iyy="7.0275e-06" iyz="0" izz="2.4842e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0423"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0196 0.0423"/></geometry>
    </collision>
  </link>
  <joint name="thumb_tip_joint" type="fixed">
    <parent link="thumb_link_3"/>
    <child link="thumb_tip"/>
    <origin xyz="0 0 0.0423" rpy="0 0 0"/>
  </joint>
  <link name="thumb_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
</robot>
