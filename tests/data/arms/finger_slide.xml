<!-- A wx250s-style arm: position servos on three arm joints and on one finger's slide joint;
     the other finger follows it through a joint equality. The fingers stay left to the
     physics: their servo holds the home keyframe's target while the arm is driven. -->
<mujoco model="finger_slide">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <default>
    <joint damping="0.2" armature="0.01"/>
    <geom type="capsule" size="0.02" contype="0" conaffinity="0" rgba="0.6 0.6 0.7 1"/>
    <position kp="100" kv="5" forcerange="-20 20"/>
  </default>
  <worldbody>
    <body name="waist" pos="0 0 0.05">
      <joint name="waist" axis="0 0 1" range="-3 3"/>
      <geom fromto="0 0 0 0 0 0.1"/>
      <body name="upper" pos="0 0 0.1">
        <joint name="shoulder" axis="0 1 0" range="-1.8 1.8"/>
        <geom fromto="0 0 0 0.2 0 0"/>
        <body name="fore" pos="0.2 0 0">
          <joint name="elbow" axis="0 1 0" range="-2 2"/>
          <geom fromto="0 0 0 0.2 0 0"/>
          <site name="tip" pos="0.25 0 0"/>
          <body name="left_finger" pos="0.2 0.01 0">
            <joint name="left_finger" type="slide" axis="0 1 0" range="0.01 0.03"/>
            <geom type="box" size="0.015 0.004 0.01" pos="0.015 0 0"/>
          </body>
          <body name="right_finger" pos="0.2 -0.01 0">
            <joint name="right_finger" type="slide" axis="0 1 0" range="-0.03 -0.01"/>
            <geom type="box" size="0.015 0.004 0.01" pos="0.015 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="left_finger" joint2="right_finger" polycoef="0 -1 0 0 0"/>
  </equality>
  <actuator>
    <position name="waist" joint="waist" ctrlrange="-3 3"/>
    <position name="shoulder" joint="shoulder" ctrlrange="-1.8 1.8" forcerange="-40 40"/>
    <position name="elbow" joint="elbow" ctrlrange="-2 2"/>
    <position name="gripper" joint="left_finger" ctrlrange="0.01 0.03" kp="50"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 -0.5 0.8 0.02 -0.02" ctrl="0 -0.5 0.8 0.02"/>
  </keyframe>
</mujoco>
