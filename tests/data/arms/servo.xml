<!-- A Menagerie-style arm: position servos (kp, kv, forcerange) on four joints, a velocity
     servo on a fifth. Run it under plant.actuation = "torque". -->
<mujoco model="servo">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <default>
    <joint damping="1" armature="0.05"/>
    <geom type="capsule" size="0.03" contype="0" conaffinity="0" rgba="0.6 0.6 0.7 1"/>
    <position kp="200" kv="10" forcerange="-40 40"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <joint name="yaw" axis="0 0 1" range="-3 3"/>
      <geom fromto="0 0 0 0 0 0.1"/>
      <body name="upper" pos="0 0 0.1">
        <joint name="pitch" axis="0 1 0" range="-2 2"/>
        <geom fromto="0 0 0 0.3 0 0"/>
        <body name="fore" pos="0.3 0 0">
          <joint name="elbow" axis="0 1 0" range="-2.5 2.5"/>
          <geom fromto="0 0 0 0.25 0 0"/>
          <body name="wrist" pos="0.25 0 0">
            <joint name="wrist" axis="1 0 0" range="-3 3"/>
            <geom fromto="0 0 0 0.08 0 0" size="0.02"/>
            <body name="hand" pos="0.08 0 0">
              <joint name="roll" axis="0 0 1" range="-3 3"/>
              <geom type="box" pos="0.03 0 0" size="0.03 0.02 0.01"/>
              <site name="tip" pos="0.06 0 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="yaw" ctrlrange="-3 3"/>
    <position joint="pitch" ctrlrange="-2 2" forcerange="-80 80"/>
    <position joint="elbow" ctrlrange="-2.5 2.5"/>
    <position joint="wrist" ctrlrange="-3 3" forcerange="-10 10"/>
    <velocity joint="roll" kv="5" ctrlrange="-3 3" forcerange="-5 5"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0.5 -1 0 0"/>
  </keyframe>
</mujoco>
