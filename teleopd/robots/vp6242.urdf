<?xml version="1.0"?>
<!--
  teleopd default arm: a 6-DOF arm modelled on the Denso VP-6242 from its public figures
  (not a vendor file; approximate geometry, no meshes), with a simple parallel gripper.
  Frames follow REP-103: base_link x forward, y left, z up; all joint zeros = arm straight up.
  Public figures used:   base to J2 280 mm, J2-J3 (upper arm) 210 mm, J3-J5 (forearm) 210 mm with a
  75 mm elbow offset, J5 to flange 70 mm;
  joint ranges J1 +-160, J2 +-120, J3 +19..+160, J4 +-160, J5 +-120, J6 +-360 deg;
  max speeds J1 250, J2 187.5, J3 250, J4 300, J5 300, J6 420 deg/s.
  tool0 is the gripper's tool centre point, 80 mm beyond the flange, z along the approach direction.
-->
<robot name="vp6242_like">
  <material name="grey"><color rgba="0.8 0.8 0.82 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.0625" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.125"/></geometry>
      <material name="dark"/>
    </visual>
    <inertial>
      <origin xyz="0 0 0.0625" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.125" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792527" upper="2.792527" velocity="4.363323" effort="20"/>
  </joint>
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.155"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.155" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="3.272492" effort="20"/>
  </joint>
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0.105" rpy="0 0 0"/>
      <geometry><box size="0.06 0.08 0.21"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0 0 0.105" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.21" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.331613" upper="2.792527" velocity="4.363323" effort="20"/>
  </joint>
  <link name="link_3">
    <visual>
      <origin xyz="-0.0375 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.09 0.07 0.06"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="-0.0375 0 0.03" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="-0.075 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792527" upper="2.792527" velocity="5.235988" effort="20"/>
  </joint>
  <link name="link_4">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="5.235988" effort="20"/>
  </joint>
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.07"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185" upper="6.283185" velocity="7.330383" effort="20"/>
  </joint>
  <link name="link_6">
    <visual>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.01"/></geometry>
      <material name="dark"/>
    </visual>
    <inertial>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="gripper_mount" type="fixed">
    <parent link="link_6"/>
    <child link="gripper_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="gripper_base">
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.03 0.09 0.04"/></geometry>
      <material name="dark"/>
    </visual>
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="gripper_finger_left_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="gripper_finger_left"/>
    <origin xyz="0 0.005 0.04" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.03" velocity="0.1" effort="20"/>
  </joint>
  <link name="gripper_finger_left">
    <visual>
      <origin xyz="0 0.005 0.03" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.06"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0 0.005 0.03" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="gripper_finger_right_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="gripper_finger_right"/>
    <origin xyz="0 -0.005 0.04" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.03" velocity="0.1" effort="20"/>
  </joint>
  <link name="gripper_finger_right">
    <visual>
      <origin xyz="0 -0.005 0.03" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.06"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0 -0.005 0.03" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="tool0_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
