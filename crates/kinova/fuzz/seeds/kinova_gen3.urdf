<?xml version="1.0"?>
<!--
  Kinova Gen3 7-DoF arm (no vision module, no gripper): geotask's fixture.

  Written by the project from the manufacturer's published figures (the GEN3_URDF_V12
  description, BSD-3-Clause, and the Gen3 specification sheet), without meshes:
  - joint origins, axes, masses, inertias and centres of mass as published;
  - the published rpy angles 3.1416 / 1.5708 are written as pi / (pi / 2) to full double
    precision, and the ~1e-16 rounding noise of the published angles is dropped;
  - joints 1, 3, 5, 7 are continuous; joints 2, 4, 6 are bounded by the specification
    sheet's ranges: +-128.9 deg, +-147.8 deg, +-120.3 deg (2.24973, 2.57960, 2.09963 rad),
    which are tighter than the V12 file's +-2.41 / +-2.66 / +-2.23 rad;
  - every joint's speed limit is 0.8727 rad/s (50 deg/s).
  At the zero configuration the EndEffector_Link origin is at about (0, -0.0249, 1.1874) m
  in base_link.
-->
<robot name="kinova_gen3" version="1.0">
  <link name="base_link">
    <inertial>
      <origin xyz="-0.000648 -0.000166 0.084487" rpy="0 0 0"/>
      <mass value="1.697"/>
      <inertia ixx="0.004622" ixy="0.000009" ixz="0.00006" iyy="0.004495" iyz="0.000009" izz="0.002079"/>
    </inertial>
  </link>
  <link name="Shoulder_Link">
    <inertial>
      <origin xyz="-0.000023 -0.010364 -0.07336" rpy="0 0 0"/>
      <mass value="1.3773"/>
      <inertia ixx="0.00457" ixy="0.000001" ixz="0.000002" iyy="0.004831" iyz="0.000448" izz="0.001409"/>
    </inertial>
  </link>
  <joint name="Actuator1" type="continuous">
    <origin xyz="0 0 0.15643" rpy="3.141592653589793 0 0"/>
    <parent link="base_link"/>
    <child link="Shoulder_Link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="0.8727"/>
  </joint>
  <link name="HalfArm1_Link">
    <inertial>
      <origin xyz="-0.000044 -0.09958 -0.013278" rpy="0 0 0"/>
      <mass value="1.1636"/>
      <inertia ixx="0.011088" ixy="0.000005" ixz="0" iyy="0.001072" iyz="-0.000691" izz="0.011255"/>
    </inertial>
  </link>
  <joint name="Actuator2" type="revolute">
    <origin xyz="0 0.005375 -0.12838" rpy="1.5707963267948966 0 0"/>
    <parent link="Shoulder_Link"/>
    <child link="HalfArm1_Link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.2497294058206907" upper="2.2497294058206907" effort="39" velocity="0.8727"/>
  </joint>
  <link name="HalfArm2_Link">
    <inertial>
      <origin xyz="-0.000044 -0.006641 -0.117892" rpy="0 0 0"/>
      <mass value="1.1636"/>
      <inertia ixx="0.010932" ixy="0" ixz="-0.000007" iyy="0.011127" iyz="0.000606" izz="0.001043"/>
    </inertial>
  </link>
  <joint name="Actuator3" type="continuous">
    <origin xyz="0 -0.21038 -0.006375" rpy="-1.5707963267948966 0 0"/>
    <parent link="HalfArm1_Link"/>
    <child link="HalfArm2_Link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="0.8727"/>
  </joint>
  <link name="ForeArm_Link">
    <inertial>
      <origin xyz="-0.000018 -0.075478 -0.015006" rpy="0 0 0"/>
      <mass value="0.9302"/>
      <inertia ixx="0.008147" ixy="-0.000001" ixz="0" iyy="0.000631" iyz="-0.0005" izz="0.008316"/>
    </inertial>
  </link>
  <joint name="Actuator4" type="revolute">
    <origin xyz="0 0.006375 -0.21038" rpy="1.5707963267948966 0 0"/>
    <parent link="HalfArm2_Link"/>
    <child link="ForeArm_Link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5795966344476193" upper="2.5795966344476193" effort="39" velocity="0.8727"/>
  </joint>
  <link name="SphericalWrist1_Link">
    <inertial>
      <origin xyz="0.000001 -0.009432 -0.063883" rpy="0 0 0"/>
      <mass value="0.6781"/>
      <inertia ixx="0.001596" ixy="0" ixz="0" iyy="0.001607" iyz="0.000256" izz="0.000399"/>
    </inertial>
  </link>
  <joint name="Actuator5" type="continuous">
    <origin xyz="0 -0.20843 -0.006375" rpy="-1.5707963267948966 0 0"/>
    <parent link="ForeArm_Link"/>
    <child link="SphericalWrist1_Link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="0.8727"/>
  </joint>
  <link name="SphericalWrist2_Link">
    <inertial>
      <origin xyz="0.000001 -0.045483 -0.00965" rpy="0 0 0"/>
      <mass value="0.6781"/>
      <inertia ixx="0.001641" ixy="0" ixz="0" iyy="0.00041" iyz="-0.000278" izz="0.001641"/>
    </inertial>
  </link>
  <joint name="Actuator6" type="revolute">
    <origin xyz="0 0.00017505 -0.10593" rpy="1.5707963267948966 0 0"/>
    <parent link="SphericalWrist1_Link"/>
    <child link="SphericalWrist2_Link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0996310901491784" upper="2.0996310901491784" effort="9" velocity="0.8727"/>
  </joint>
  <link name="Bracelet_Link">
    <inertial>
      <origin xyz="-0.000281 -0.011402 -0.029798" rpy="0 0 0"/>
      <mass value="0.5006"/>
      <inertia ixx="0.000587" ixy="0.000003" ixz="0.000003" iyy="0.000369" iyz="0.000118" izz="0.000609"/>
    </inertial>
  </link>
  <joint name="Actuator7" type="continuous">
    <origin xyz="0 -0.10593 -0.00017505" rpy="-1.5707963267948966 0 0"/>
    <parent link="SphericalWrist2_Link"/>
    <child link="Bracelet_Link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="0.8727"/>
  </joint>
  <link name="EndEffector_Link"/>
  <joint name="EndEffector" type="fixed">
    <origin xyz="0 0 -0.061525" rpy="3.141592653589793 0 0"/>
    <parent link="Bracelet_Link"/>
    <child link="EndEffector_Link"/>
  </joint>
</robot>
