<!-- An iiwa-style file without any force limit: motors with no ctrlrange nor forcerange, joints
     with no actuatorfrcrange. The run says once that the torque is unlimited, and the summary
     records it. -->
<mujoco model="no_force_limits">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint damping="0.5" armature="0.02"/>
    <geom type="capsule" size="0.03" contype="0" conaffinity="0" rgba="0.6 0.6 0.7 1"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0.1">
      <joint name="a1" axis="0 0 1" range="-2.9 2.9"/>
      <geom fromto="0 0 0 0 0 0.2"/>
      <body name="link2" pos="0 0 0.2">
        <joint name="a2" axis="0 1 0" range="-2 2"/>
        <geom fromto="0 0 0 0.3 0 0"/>
        <site name="tip" pos="0.3 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="t1" joint="a1"/>
    <motor name="t2" joint="a2"/>
  </actuator>
</mujoco>
