<!-- A three-joint arm with a Franka-style hand: two finger slides coupled by a joint equality
     and by a fixed tendon, which a position actuator on the tendon drives (the gripper), beside
     the arm's three motors. The fingers are left to the physics; the gripper holds the home
     keyframe's ctrl. -->
<mujoco model="tendon_gripper">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint damping="0.5" armature="0.02"/>
    <geom type="capsule" size="0.03" rgba="0.6 0.6 0.7 1"/>
    <motor ctrlrange="-1 1" gear="40"/>
  </default>
  <worldbody>
    <geom name="pedestal" type="cylinder" size="0.08 0.05" pos="0 0 0.05" rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0.1">
      <joint name="j1" axis="0 0 1" range="-2.5 2.5"/>
      <geom name="link1" fromto="0 0 0.04 0 0 0.2"/>
      <body name="link2" pos="0 0 0.2">
        <joint name="j2" axis="0 1 0" range="-2 2"/>
        <geom name="link2" fromto="0 0 0 0.3 0 0"/>
        <body name="link3" pos="0.3 0 0">
          <joint name="j3" axis="0 1 0" range="-2 2"/>
          <geom name="link3" fromto="0 0 0 0.2 0 0" size="0.025"/>
          <body name="hand" pos="0.2 0 0">
            <geom name="palm" type="box" size="0.02 0.05 0.01" pos="0.02 0 0"/>
            <site name="tip" pos="0.08 0 0"/>
            <body name="left_finger" pos="0.04 0.01 0">
              <joint name="finger_left" type="slide" axis="0 1 0" range="0 0.04" damping="5"/>
              <geom name="left_pad" type="box" size="0.02 0.005 0.01" pos="0.02 0 0"/>
            </body>
            <body name="right_finger" pos="0.04 -0.01 0">
              <joint name="finger_right" type="slide" axis="0 -1 0" range="0 0.04" damping="5"/>
              <geom name="right_pad" type="box" size="0.02 0.005 0.01" pos="0.02 0 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>
  <tendon>
    <fixed name="split">
      <joint joint="finger_left" coef="0.5"/>
      <joint joint="finger_right" coef="0.5"/>
    </fixed>
  </tendon>
  <equality>
    <joint name="fingers" joint1="finger_left" joint2="finger_right" solimp="0.95 0.99 0.001"
           solref="0.005 1"/>
  </equality>
  <actuator>
    <motor name="m1" joint="j1"/>
    <motor name="m2" joint="j2"/>
    <motor name="m3" joint="j3"/>
    <general name="gripper" tendon="split" ctrlrange="0 255" forcerange="-50 50"
             gainprm="0.0001568" biasprm="0 -100 -10"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0.3 -0.6 0.02 0.02" ctrl="0 0 0 200"/>
  </keyframe>
</mujoco>
