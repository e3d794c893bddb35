<?xml version="1.0"?>
<!-- Point robot (Safety-Gym style puck). Generated numbers: mass 1.0 kg, I_zz 0.005 kg m^2, CoM at the base frame origin. -->
<robot name="point">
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
    <inertial><origin xyz="0 0 0"/><mass value="1"/><inertia ixx="0.002708333333" ixy="0" ixz="0" iyy="0.002708333333" iyz="0" izz="0.005"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
    <visual><origin xyz="0.08 0 0.03" rpy="0 0 0"/><geometry><box size="0.04 0.02 0.01"/></geometry></visual>
  </link>
</robot>
