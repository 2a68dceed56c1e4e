<!--
  Two-link planar arm: the "unknown" plant of ioc-mujoco.

  Parameters: the Pelican arm of Kelly, Santibanez and Loria, "Control of Robot Manipulators in
  Joint Space" (see docs/reference/paper_reading.md). The arm lies in the horizontal plane: both joint axes are
  parallel to gravity, so gravity exerts no joint torque, as in the paper's eq. (36).

  With each body's inertial frame at its centre of mass (lc along the link) and the joint-axis
  (z) component of its central inertia equal to I, MuJoCo's mass matrix equals the paper's D(q),
  and qfrc_bias - qfrc_passive equals V(q, dq) + F(dq) (tests/test_model.py checks both).

  Geoms are for viewing only: they have no contacts and no mass (inertiafromgeom="false").
-->
<mujoco model="two_link_planar">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <!-- RK4 at 1 ms: the most accurate of MuJoCo's integrators at the control period;
       README "Integrator" gives the measured errors against a 10 us reference. -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <!-- autoreset off: a diverging run must show up as a non-finite state, not a silent reset. -->
    <flag contact="disable" autoreset="disable"/>
  </option>

  <default>
    <geom type="capsule" size="0.02" contype="0" conaffinity="0" group="1" rgba="0.3 0.5 0.8 1"/>
    <joint type="hinge" axis="0 0 1" limited="false" armature="0"/>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="base" type="cylinder" pos="0 0 -0.02" size="0.04 0.02" rgba="0.2 0.2 0.2 1"/>
    <body name="link1" pos="0 0 0">
      <!-- mu1 = 2.288 N m s/rad viscous friction -->
      <joint name="joint1" damping="2.288"/>
      <!-- m1 = 6.5225 kg at lc1 = 0.0983 m; I1 = 0.1213 kg m^2 about the centre of mass (z).
           The x, y components do not enter planar dynamics; they only satisfy the triangle
           inequality. -->
      <inertial pos="0.0983 0 0" mass="6.5225" diaginertia="0.001213 0.1213 0.1213"/>
      <geom name="link1" fromto="0 0 0 0.26 0 0"/>
      <body name="link2" pos="0.26 0 0">
        <!-- mu2 = 0.175 N m s/rad -->
        <joint name="joint2" damping="0.175"/>
        <!-- m2 = 2.0458 kg at lc2 = 0.0229 m; I2 = 0.0116 kg m^2 -->
        <inertial pos="0.0229 0 0" mass="2.0458" diaginertia="0.000116 0.0116 0.0116"/>
        <geom name="link2" fromto="0 0 0 0.26 0 0" rgba="0.8 0.5 0.3 1"/>
        <site name="tip" pos="0.26 0 0" size="0.01"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Torque limits of the Pelican's drives: 150 N m and 15 N m. -->
    <motor name="motor1" joint="joint1" ctrlrange="-150 150"/>
    <motor name="motor2" joint="joint2" ctrlrange="-15 15"/>
  </actuator>
</mujoco>
