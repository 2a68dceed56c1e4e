<!-- A three-link planar arm, to check that the identifier and controller are generic in N. -->
<mujoco model="three_link_planar">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" integrator="RK4"><flag contact="disable" autoreset="disable"/></option>
  <default>
    <geom type="capsule" size="0.02" contype="0" conaffinity="0"/>
    <joint type="hinge" axis="0 0 1"/>
  </default>
  <worldbody>
    <body name="l1">
      <joint name="j1" damping="1.0"/>
      <inertial pos="0.1 0 0" mass="3" diaginertia="0.001 0.05 0.05"/>
      <geom fromto="0 0 0 0.2 0 0"/>
      <body name="l2" pos="0.2 0 0">
        <joint name="j2" damping="0.5"/>
        <inertial pos="0.08 0 0" mass="1.5" diaginertia="0.001 0.02 0.02"/>
        <geom fromto="0 0 0 0.2 0 0"/>
        <body name="l3" pos="0.2 0 0">
          <joint name="j3" damping="0.2"/>
          <inertial pos="0.05 0 0" mass="0.5" diaginertia="0.0001 0.005 0.005"/>
          <geom fromto="0 0 0 0.1 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-80 80"/>
    <motor joint="j2" ctrlrange="-30 30"/>
    <motor joint="j3" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
