<?xml version="1.0"?>
<robot name="cfsr">
  <mujoco><compiler boundmass="1e-9" boundinertia="1e-12" fusestatic="false" discardvisual="false"/></mujoco>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="200"/>
      <inertia ixx="8.33333333" ixy="0" ixz="0" iyy="8.33333333" iyz="0" izz="8.33333333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.5"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.5"/></geometry>
    </collision>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="-0.08 0 0" rpy="0 0 0"/>
      <mass value="7"/>
      <inertia ixx="0.0056" ixy="0" ixz="0" iyy="0.0177333333" iyz="0" izz="0.0177333333"/>
    </inertial>
    <visual>
      <origin xyz="-0.08 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.08 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.16"/></geometry>
    </collision>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.0280416667" ixy="0" ixz="0" iyy="0.0280416667" iyz="0" izz="0.004"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.25"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.25"/></geometry>
    </collision>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="-0.05 0 0" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0032" ixy="0" ixz="0" iyy="0.00493333333" iyz="0" izz="0.00493333333"/>
    </inertial>
    <visual>
      <origin xyz="-0.05 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.05 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
    </collision>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="-0.08 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0016" ixy="0" ixz="0" iyy="0.00506666667" iyz="0" izz="0.00506666667"/>
    </inertial>
    <visual>
      <origin xyz="-0.08 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.16"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.08 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.16"/></geometry>
    </collision>
  </link>
  <link name="wrist">
  </link>
  <link name="link5">
    <inertial>
      <origin xyz="-0.036 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.000832" iyz="0" izz="0.000832"/>
    </inertial>
    <visual>
      <origin xyz="-0.036 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.072"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.036 0 0" rpy="0 -1.57079633 0"/>
      <geometry><cylinder radius="0.04" length="0.072"/></geometry>
    </collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="-0.25 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.96705973" upper="2.96705973" effort="20" velocity="0.15"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="-0.16 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96705973" upper="2.96705973" effort="20" velocity="0.15"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96705973" upper="2.96705973" effort="20" velocity="0.15"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.1 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.96705973" upper="2.96705973" effort="20" velocity="0.15"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="wrist"/>
    <origin xyz="-0.16 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.96705973" upper="2.96705973" effort="20" velocity="0.15"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="wrist"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.96705973" upper="2.96705973" effort="20" velocity="0.15"/>
  </joint>
  <link name="ee"/>
  <joint name="ee_fixed" type="fixed">
    <parent link="link5"/>
    <child link="ee"/>
    <origin xyz="-0.072 0 0" rpy="0 0 0"/>
  </joint>
</robot>
