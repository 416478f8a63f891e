<?xml version="1.0"?>
<!--
  Quanser SRV02 + ROTPEN rotary (Furuta) inverted pendulum (docs/platforms.md#rotary-pendulum).

  theta1: arm yaw about the vertical axis (actuated, DC motor through a gearbox; the
          motor is a separate block, see eic_drake.motor). Positive counter-clockwise
          seen from above.
  theta2: pendulum angle about the arm's long axis (unactuated), 0 = upright.
          With the axis along +x of the arm, D12 = -m_p L_r l_p cos(theta2), the sign of
          the paper's Appendix B1 and of its nominal model S^n1.

  Arm:       L_r = 0.216 m, J_r = 9.98e-4 kg m^2 about the pivot (the arm's centre of mass
             is put on the motor axis, so J_r is the whole arm inertia about that axis),
             viscous damping B_r = 0.0024 N m s/rad.
  Pendulum:  m_p = 0.127 kg, L_p = 0.337 m, pivot to centre of mass l_p = 0.156 m,
             J_p = 1.2e-3 kg m^2 about the centre of mass (transverse axes), axial
             inertia 1.4e-6 kg m^2 (a 4.75 mm radius rod), damping B_p = 0.0024 N m s/rad.
  No <limit effort>: the amplifier limit (+-10 V) is an explicit Saturation block.
-->
<robot name="furuta">
  <link name="world"/>
  <link name="base">
    <visual>
      <origin xyz="0 0 0.1"/>
      <geometry><cylinder radius="0.05" length="0.2"/></geometry>
    </visual>
  </link>
  <joint name="base_weld" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0"/>
  </joint>

  <link name="arm">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.257"/>
      <inertia ixx="1.0e-5" ixy="0" ixz="0" iyy="9.98e-4" iyz="0" izz="9.98e-4"/>
    </inertial>
    <visual>
      <origin xyz="0.108 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.006" length="0.216"/></geometry>
    </visual>
  </link>
  <joint name="theta1" type="continuous">
    <parent link="base"/>
    <child link="arm"/>
    <origin xyz="0 0 0.2"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.0024"/>
  </joint>

  <link name="pendulum">
    <inertial>
      <origin xyz="0 0 0.156"/>
      <mass value="0.127"/>
      <inertia ixx="1.2e-3" ixy="0" ixz="0" iyy="1.2e-3" iyz="0" izz="1.4e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1685"/>
      <geometry><cylinder radius="0.00475" length="0.337"/></geometry>
    </visual>
  </link>
  <joint name="theta2" type="continuous">
    <parent link="arm"/>
    <child link="pendulum"/>
    <origin xyz="0.216 0 0"/>
    <axis xyz="1 0 0"/>
    <dynamics damping="0.0024"/>
  </joint>

  <transmission type="SimpleTransmission" name="theta1_transmission">
    <actuator name="theta1_motor"/>
    <joint name="theta1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
