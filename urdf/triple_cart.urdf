<?xml version="1.0"?>
<!--
  Triple inverted pendulum on a cart (paper 001 section V; docs/platforms.md, docs/findings.md).

  x:       cart position along world +x (prismatic, actuated by a horizontal force).
  theta1:  link 1 relative to the cart (unactuated);
  theta2:  link 2 relative to link 1; theta3: link 3 relative to link 2 (unactuated).
           0 = upright. The joint axes are -y so that a positive angle leans a link toward
           -x; in absolute angles phi_i = theta1 + ... + theta_i the mass matrix is then
           exactly the paper's printed D (D_x,phi_i = -M_i cos phi_i).
  Parameters (values a public simulator attributes to Medrano-Cerda's rig, docs/findings.md;
  uniform rods, centre of mass at mid-length, J_i = m_i l_i^2 / 12):
           cart 2.4 kg; links m = (1.323, 1.389, 0.8655) kg, l = (0.402, 0.332, 0.720) m.
  No joint damping; friction is a reality-gap option. No <limit effort>.
-->
<robot name="triple_cart">
  <link name="world"/>
  <link name="cart">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="2.4"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <geometry><box size="0.2 0.1 0.08"/></geometry>
    </visual>
  </link>
  <joint name="x" type="prismatic">
    <parent link="world"/>
    <child link="cart"/>
    <origin xyz="0 0 0.1"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1e6" upper="1e6"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.2010"/>
      <mass value="1.323"/>
      <inertia ixx="0.017816841" ixy="0" ixz="0" iyy="0.017816841" iyz="0" izz="1.0e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2010"/>
      <geometry><cylinder radius="0.01" length="0.402"/></geometry>
    </visual>
  </link>
  <joint name="theta1" type="continuous">
    <parent link="cart"/>
    <child link="link1"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 -1 0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.1660"/>
      <mass value="1.389"/>
      <inertia ixx="0.012758428" ixy="0" ixz="0" iyy="0.012758428" iyz="0" izz="1.0e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1660"/>
      <geometry><cylinder radius="0.01" length="0.332"/></geometry>
    </visual>
  </link>
  <joint name="theta2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.402"/>
    <axis xyz="0 -1 0"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.3600"/>
      <mass value="0.8655"/>
      <inertia ixx="0.0373896" ixy="0" ixz="0" iyy="0.0373896" iyz="0" izz="1.0e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3600"/>
      <geometry><cylinder radius="0.01" length="0.72"/></geometry>
    </visual>
  </link>
  <joint name="theta3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.332"/>
    <axis xyz="0 -1 0"/>
  </joint>

  <transmission type="SimpleTransmission" name="x_transmission">
    <actuator name="x_force"/>
    <joint name="x"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
