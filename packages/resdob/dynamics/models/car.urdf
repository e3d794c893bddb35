<?xml version="1.0"?>
<!-- Differential-drive Car: chassis, two driven wheels on the axle through the base origin (y = +-0.1 m), rear caster. Total 1.25 kg, CoM at the base origin. Wheels and caster are welded: their spin is an actuator state of the force law. -->
<robot name="car">
  <!-- Planar base: prismatic x, prismatic y, then yaw about z. The two slider links are massless;
       gravity (along -z) does no work on these joints, so the world is effectively planar. -->
  <link name="world"/>
  <link name="slider_x"/>
  <link name="slider_y"/>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="slider_x"/><axis xyz="1 0 0"/>
    <limit lower="-10000" upper="10000" effort="1e6" velocity="1e3"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="slider_x"/><child link="slider_y"/><axis xyz="0 1 0"/>
    <limit lower="-10000" upper="10000" effort="1e6" velocity="1e3"/>
  </joint>
  <joint name="yaw" type="continuous">
    <parent link="slider_y"/><child link="base_link"/><axis xyz="0 0 1"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="0.005 0 0"/><mass value="1"/><inertia ixx="0.003633333333" ixy="0" ixz="0" iyy="0.005508333333" iyz="0" izz="0.008541666667"/></inertial>
    <visual><origin xyz="0.005 0 0" rpy="0 0 0"/><geometry><box size="0.25 0.2 0.06"/></geometry></visual>
    <collision><origin xyz="0.005 0 0" rpy="0 0 0"/><geometry><box size="0.25 0.2 0.06"/></geometry></collision>
  </link>
  <link name="wheel_left">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="6.583333333e-05" ixy="0" ixz="0" iyy="0.000125" iyz="0" izz="6.583333333e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><cylinder radius="0.05" length="0.02"/></geometry></visual>
  </link>
  <joint name="wheel_left_weld" type="fixed"><parent link="base_link"/><child link="wheel_left"/><origin xyz="0 0.1 -0.02"/></joint>
  <link name="wheel_right">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="6.583333333e-05" ixy="0" ixz="0" iyy="0.000125" iyz="0" izz="6.583333333e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><cylinder radius="0.05" length="0.02"/></geometry></visual>
  </link>
  <joint name="wheel_right_weld" type="fixed"><parent link="base_link"/><child link="wheel_right"/><origin xyz="0 -0.1 -0.02"/></joint>
  <link name="caster">
    <inertial><origin xyz="0 0 0"/><mass value="0.05"/><inertia ixx="8e-06" ixy="0" ixz="0" iyy="8e-06" iyz="0" izz="8e-06"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.02"/></geometry></visual>
  </link>
  <joint name="caster_weld" type="fixed"><parent link="base_link"/><child link="caster"/><origin xyz="-0.1 0 -0.05"/></joint>
</robot>
