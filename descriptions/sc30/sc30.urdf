<?xml version="1.0"?>
<!--
  Reference robot of sprayarm: an 8-joint hydraulic shotcrete spraying arm of the
  MEYCO Robojet sc-30 kind, plus the nozzle circling joint 9.
  Every number is explained in README.md beside this file.
  Units: metres, radians, seconds (URDF convention).
  Frame O = base_link: x forward along the tunnel axis, y left, z up.
  Home q = 0: both booms horizontal along +x, nozzle (jet = z of nozzle_tip) pointing up.

  T_O_tcp = Rz(q1) Tr(a1,0,h1) Ry(-q2) Tr(L1+q3,0,0) Ry(-q4) Rz(q5)
            Tr(L2+q6,0,0) Rx(q7) Tr(a7,0,0) Ry(q8) Tr(0,0,Ln)
  a1 = 0.5, h1 = 2.2, L1 = 3.0, L2 = 2.5, a7 = 0.4, Ln = 0.6
  (URDF has no field for oil weights or constraints: see sc30.yaml.)
  The effort values are placeholders required by the URDF schema; no dynamics uses them.
-->
<robot name="sc30">
  <material name="boom_yellow"><color rgba="0.95 0.75 0.10 1.0"/></material>
  <material name="steel"><color rgba="0.55 0.57 0.60 1.0"/></material>
  <material name="dark"><color rgba="0.20 0.20 0.22 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.45" length="1.0"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- joint 1: boom slew about the vertical axis -->
  <joint name="boom_slew" type="revolute">
    <parent link="base_link"/>
    <child link="turret"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" velocity="0.15" effort="1e6"/>
  </joint>
  <link name="turret">
    <visual>
      <origin xyz="0.25 0 1.6" rpy="0 0 0"/>
      <geometry><box size="0.7 0.6 1.2"/></geometry>
      <material name="boom_yellow"/>
    </visual>
  </link>

  <!-- joint 2: main boom lift; axis -y so that a positive angle raises the boom -->
  <joint name="main_boom_lift" type="revolute">
    <parent link="turret"/>
    <child link="boom_1"/>
    <origin xyz="0.5 0 2.2" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.3490658503988659" upper="1.2217304763960306" velocity="0.12" effort="1e6"/>
  </joint>
  <link name="boom_1">
    <visual>
      <origin xyz="1.5 0 0" rpy="0 0 0"/>
      <geometry><box size="3.0 0.40 0.40"/></geometry>
      <material name="boom_yellow"/>
    </visual>
  </link>

  <!-- joint 3: telescope 1 (stroke 1.85 m) -->
  <joint name="telescope_1" type="prismatic">
    <parent link="boom_1"/>
    <child link="telescope_1_inner"/>
    <origin xyz="3.0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="1.85" velocity="0.25" effort="1e6"/>
  </joint>
  <link name="telescope_1_inner">
    <visual>
      <origin xyz="-0.95 0 0" rpy="0 0 0"/>
      <geometry><box size="2.1 0.30 0.30"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <!-- joint 4: knuckle lift, parallel to joint 2 at home -->
  <joint name="knuckle_lift" type="revolute">
    <parent link="telescope_1_inner"/>
    <child link="knuckle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.5235987755982988" upper="1.0471975511965976" velocity="0.20" effort="1e6"/>
  </joint>
  <link name="knuckle">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.22" length="0.36"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- joint 5: outer boom swing, parallel to joint 1 at home -->
  <joint name="outer_boom_swing" type="revolute">
    <parent link="knuckle"/>
    <child link="boom_2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981633974483" upper="0.7853981633974483" velocity="0.20" effort="1e6"/>
  </joint>
  <link name="boom_2">
    <visual>
      <origin xyz="1.25 0 0" rpy="0 0 0"/>
      <geometry><box size="2.5 0.30 0.28"/></geometry>
      <material name="boom_yellow"/>
    </visual>
  </link>

  <!-- joint 6: telescope 2 (stroke 3.0 m) -->
  <joint name="telescope_2" type="prismatic">
    <parent link="boom_2"/>
    <child link="telescope_2_inner"/>
    <origin xyz="2.5 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="3.0" velocity="0.35" effort="1e6"/>
  </joint>
  <link name="telescope_2_inner">
    <visual>
      <origin xyz="-1.5 0 0" rpy="0 0 0"/>
      <geometry><box size="3.2 0.22 0.20"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <!-- joint 7: head rotation about the boom axis -->
  <joint name="head_rotation" type="revolute">
    <parent link="telescope_2_inner"/>
    <child link="head"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="0.6" effort="1e6"/>
  </joint>
  <link name="head">
    <visual>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.20 0.20"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- joint 8: nozzle tilt -->
  <joint name="nozzle_tilt" type="revolute">
    <parent link="head"/>
    <child link="nozzle"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" velocity="0.6" effort="1e6"/>
  </joint>
  <link name="nozzle">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.3"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- joint 9: nozzle circling about the jet axis; not part of the kinematic model
       (sc30.yaml names it); its cone angle lives in sc30.yaml -->
  <joint name="nozzle_circling" type="continuous">
    <parent link="nozzle"/>
    <child link="nozzle_end"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit velocity="6.3" effort="1e6"/>
  </joint>
  <link name="nozzle_end">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <!-- tool centre point: the nozzle tip, jet along its z axis -->
  <joint name="nozzle_tip_fixed" type="fixed">
    <parent link="nozzle_end"/>
    <child link="nozzle_tip"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
  </joint>
  <link name="nozzle_tip"/>
</robot>
