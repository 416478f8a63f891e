<?xml version="1.0"?>
<!--
  3-link rotary inverted pendulum ("leg"), paper 000 section 6.2 / Appendix B2, docs/platforms.md, docs/findings.md.

  Geometry "B2" (the literal Appendix-B2 reading): joint 3 at the tip of link 2, at (0, l2, 0)
  in link 2's frame. At theta3 = 0, D32 = D33 in relative coordinates: pitching link 2 only
  lifts link 3's pivot and does not tilt it, so theta2 cannot balance link 3 (docs/findings.md).
  theta1: yaw of link 1 about the vertical axis (actuated).
  theta2: pitch of link 2 about link 1's long axis (+x of link 1), actuated;
          theta2 = 0 has link 2 horizontal, pointing along +y of link 1.
  theta3: link 3 (a pendulum) about an axis parallel to joint 2, unactuated;
          link 3 is mounted perpendicular to link 2 and is upright when theta2 + theta3 = 0.

  Parameters (Appendix B2; uniform links, centre of mass at mid-length, J about the
  centre of mass): m = (0.7, 1.3, 0.3) kg, l = (0.065, 0.23, 0.25) m,
  J = (0.0008, 0.005, 0.003) kg m^2. The axial inertias (not given in the paper) are small.
  Joint damping (not given in the paper): 0.005 N m s/rad on theta1 and theta2,
  0.0005 N m s/rad on theta3. No <limit effort>: torque limits are Saturation blocks.
-->
<robot name="leg3_b2">
  <link name="world"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.0325 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="1.0e-5" ixy="0" ixz="0" iyy="8.0e-4" iyz="0" izz="8.0e-4"/>
    </inertial>
    <visual>
      <origin xyz="0.0325 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.01" length="0.065"/></geometry>
    </visual>
  </link>
  <joint name="theta1" type="continuous">
    <parent link="world"/>
    <child link="link1"/>
    <origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.005"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0 0.115 0"/>
      <mass value="1.3"/>
      <inertia ixx="5.0e-3" ixy="0" ixz="0" iyy="1.0e-4" iyz="0" izz="5.0e-3"/>
    </inertial>
    <visual>
      <origin xyz="0 0.115 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.012" length="0.23"/></geometry>
    </visual>
  </link>
  <joint name="theta2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.065 0 0"/>
    <axis xyz="1 0 0"/>
    <dynamics damping="0.005"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.125"/>
      <mass value="0.3"/>
      <inertia ixx="3.0e-3" ixy="0" ixz="0" iyy="3.0e-3" iyz="0" izz="1.0e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.125"/>
      <geometry><cylinder radius="0.006" length="0.25"/></geometry>
    </visual>
  </link>
  <joint name="theta3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0.23 0"/>
    <axis xyz="1 0 0"/>
    <dynamics damping="0.0005"/>
  </joint>

  <transmission type="SimpleTransmission" name="theta1_transmission">
    <actuator name="theta1_motor"/>
    <joint name="theta1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="theta2_transmission">
    <actuator name="theta2_motor"/>
    <joint name="theta2"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
