<!-- A reference that would collide: the elbow starts folded (home) with a wide range, so the
     reference derived from the range alone would fold the forearm into the upper arm's
     base post. The check before the run shrinks the elbow's amplitude. -->
<mujoco model="colliding_reference">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 0"/>
  <default>
    <joint damping="0.5" armature="0.02"/>
    <geom type="capsule" size="0.025" rgba="0.6 0.6 0.7 1"/>
    <motor ctrlrange="-30 30"/>
  </default>
  <worldbody>
    <geom name="post" type="cylinder" fromto="0 0 0 0 0 0.25" size="0.05" rgba="0.3 0.3 0.3 1"/>
    <body name="upper" pos="0 0 0.3">
      <joint name="shoulder" axis="0 0 1" range="-3 3"/>
      <geom name="upper" fromto="0 0 0 0.3 0 0"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" axis="0 0 1" range="-3 3"/>
        <geom name="fore" fromto="0 0 0 0.28 0 -0.1"/>
        <site name="tip" pos="0.28 0 -0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder"/>
    <motor joint="elbow"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 2.2"/>
  </keyframe>
</mujoco>
