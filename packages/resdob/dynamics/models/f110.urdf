<?xml version="1.0"?>
<!-- F1/10 car: F1TENTH gym parameters, total mass 3.74 kg, l_f 0.15875 m, l_r 0.17145 m, I_z 0.04712 kg m^2 about the CoM at the base origin. Wheels welded: steering angle and wheel spin are actuator states of the force law. -->
<robot name="f110">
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
    <inertial><origin xyz="0.0007604790419 0 0"/><mass value="3.34"/><inertia ixx="0.01204526855" ixy="0" ixz="0" iyy="0.02409053711" iyz="0" izz="0.03011317138"/></inertial>
    <visual><origin xyz="0.0007604790419 0 0.03" rpy="0 0 0"/><geometry><box size="0.5 0.26 0.1"/></geometry></visual>
    <collision><origin xyz="0.0007604790419 0 0.03" rpy="0 0 0"/><geometry><box size="0.5 0.26 0.1"/></geometry></collision>
  </link>
  <link name="wheel_front_left">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="8.1391e-05" ixy="0" ixz="0" iyy="0.000129032" iyz="0" izz="8.1391e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><cylinder radius="0.0508" length="0.045"/></geometry></visual>
  </link>
  <joint name="wheel_front_left_weld" type="fixed"><parent link="base_link"/><child link="wheel_front_left"/><origin xyz="0.15875 0.12 0"/></joint>
  <link name="wheel_front_right">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="8.1391e-05" ixy="0" ixz="0" iyy="0.000129032" iyz="0" izz="8.1391e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><cylinder radius="0.0508" length="0.045"/></geometry></visual>
  </link>
  <joint name="wheel_front_right_weld" type="fixed"><parent link="base_link"/><child link="wheel_front_right"/><origin xyz="0.15875 -0.12 0"/></joint>
  <link name="wheel_rear_left">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="8.1391e-05" ixy="0" ixz="0" iyy="0.000129032" iyz="0" izz="8.1391e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><cylinder radius="0.0508" length="0.045"/></geometry></visual>
  </link>
  <joint name="wheel_rear_left_weld" type="fixed"><parent link="base_link"/><child link="wheel_rear_left"/><origin xyz="-0.17145 0.12 0"/></joint>
  <link name="wheel_rear_right">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/><inertia ixx="8.1391e-05" ixy="0" ixz="0" iyy="0.000129032" iyz="0" izz="8.1391e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963268 0 0"/><geometry><cylinder radius="0.0508" length="0.045"/></geometry></visual>
  </link>
  <joint name="wheel_rear_right_weld" type="fixed"><parent link="base_link"/><child link="wheel_rear_right"/><origin xyz="-0.17145 -0.12 0"/></joint>
</robot>
