<robot name="my_gripper">
  <link name="base">
    <inertial><mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><mesh filename="meshes/palm.stl"/></geometry></visual>
    <collision><geometry><mesh filename="meshes/palm.stl"/></geometry></collision>
  </link>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed">
    <origin xyz="0 0 0.09" rpy="0 0 0"/><parent link="base"/><child link="tcp"/>
  </joint>
  <link name="left_pad">
    <collision><origin xyz="0 0 0.07"/><geometry><box size="0.02 0.01 0.04"/></geometry></collision>
  </link>
  <link name="right_pad">
    <collision><origin xyz="0 0 0.07"/><geometry><box size="0.02 0.01 0.04"/></geometry></collision>
  </link>
  <joint name="left_joint" type="prismatic">
    <origin xyz="0 0.005 0"/><parent link="base"/><child link="left_pad"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="50" velocity="0.1"/>
  </joint>
  <joint name="right_joint" type="prismatic">
    <origin xyz="0 -0.005 0"/><parent link="base"/><child link="right_pad"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="50" velocity="0.1"/>
    <mimic joint="left_joint" multiplier="1" offset="0"/>
  </joint>
</robot>
