<?xml version="1.0"?>
<!-- The seed report's arm: point masses 3 kg and 1 kg at the ends of links of 0.5 m and 0.3 m,
     joints about z, the arm in the x-y plane (gravity along -y is given when the file is read). -->
<robot name="seed_arm">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0.5 0 0"/><mass value="3"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="lower">
    <inertial><origin xyz="0.3 0 0"/><mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="shoulder" type="revolute">
    <limit lower="-1000" upper="1000" effort="100" velocity="100"/>
    <parent link="base"/><child link="upper"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <limit lower="-1000" upper="1000" effort="100" velocity="100"/>
    <parent link="upper"/><child link="lower"/><origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="lower"/><child link="tip"/><origin xyz="0.3 0 0"/>
  </joint>
</robot>
