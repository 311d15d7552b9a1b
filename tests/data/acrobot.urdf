<?xml version="1.0"?>
<!-- Drake's acrobot (m 1, 1 kg; l 1, 2 m; lc 0.5, 1 m; I 0.083, 0.33 kg m^2 about the centres of
     mass; damping 0.1 N m s on both joints; the elbow driven), in the x-z plane about y as Drake
     writes it, with its zero pose outstretched along -x (so that up x axis is the arm's horizontal). -->
<robot name="acrobot">
  <link name="base_link"/>
  <link name="upper_link">
    <inertial><origin xyz="-0.5 0 0"/><mass value="1"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.083" iyz="0" izz="0.083"/></inertial>
  </link>
  <link name="lower_link">
    <inertial><origin xyz="-1 0 0"/><mass value="1"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.33" iyz="0" izz="0.33"/></inertial>
  </link>
  <link name="hand"/>
  <joint name="shoulder" type="revolute">
    <limit lower="-1000" upper="1000" effort="100" velocity="100"/>
    <parent link="base_link"/><child link="upper_link"/><axis xyz="0 1 0"/>
    <dynamics damping="0.1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <limit lower="-1000" upper="1000" effort="100" velocity="100"/>
    <parent link="upper_link"/><child link="lower_link"/><origin xyz="-1 0 0"/><axis xyz="0 1 0"/>
    <dynamics damping="0.1"/>
  </joint>
  <joint name="hand_joint" type="fixed">
    <parent link="lower_link"/><child link="hand"/><origin xyz="-2 0 0"/>
  </joint>
  <transmission type="SimpleTransmission" name="elbow_trans">
    <actuator name="elbow_motor"/>
    <joint name="elbow"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
