<!--
  A seven-joint arm under gravity, in the style of the 7-DOF arms of MuJoCo Menagerie (a
  shoulder of three axes, an elbow, a wrist of three axes), with torque motors. Written for
  ioc-mujoco as the open testbed's example of an arm that is not the paper's: run it with
  `ioc-mujoco run --model seven_joint_arm`.

  Torque limits come from the joints' actuatorfrcrange (the motors are unlimited); the wrist
  carries a mesh (assets/hex_link.obj); the "home" keyframe is the start pose. Link masses come
  from the geoms (density of aluminium, 2700 kg/m^3, hollowed by a factor: see density).
-->
<mujoco model="seven_joint_arm">
  <compiler angle="radian" autolimits="true" meshdir="assets"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <asset>
    <mesh name="hex_link" file="hex_link.obj"/>
  </asset>
  <default>
    <joint type="hinge" damping="0.5" armature="0.05" actuatorfrclimited="true"/>
    <geom type="capsule" size="0.04" density="900" contype="0" conaffinity="0"
          rgba="0.85 0.85 0.88 1"/>
    <motor gear="1"/>
    <default class="shoulder">
      <joint actuatorfrcrange="-80 80"/>
    </default>
    <default class="elbow">
      <joint actuatorfrcrange="-40 40"/>
      <geom size="0.035" rgba="0.3 0.45 0.8 1"/>
    </default>
    <default class="wrist">
      <joint actuatorfrcrange="-12 12" damping="0.1" armature="0.02"/>
      <geom size="0.03" rgba="0.25 0.25 0.3 1"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.05" size="0.09 0.05" rgba="0.2 0.2 0.2 1"/>
    <body name="link1" pos="0 0 0.1">
      <joint name="shoulder_yaw" class="shoulder" axis="0 0 1" range="-2.9 2.9"/>
      <geom fromto="0 0 0 0 0 0.25"/>
      <body name="link2" pos="0 0 0.25">
        <joint name="shoulder_pitch" class="shoulder" axis="0 1 0" range="-1.8 1.8"/>
        <geom type="sphere" size="0.055" rgba="0.3 0.45 0.8 1"/>
        <body name="link3" pos="0 0 0">
          <joint name="shoulder_roll" class="shoulder" axis="0 0 1" range="-2.9 2.9"/>
          <geom fromto="0 0 0 0 0 0.3"/>
          <body name="link4" pos="0 0 0.3">
            <joint name="elbow" class="elbow" axis="0 1 0" range="-3.0 0.1"/>
            <geom fromto="0 0 0 0 0 0.28"/>
            <body name="link5" pos="0 0 0.28">
              <joint name="wrist_roll" class="wrist" axis="0 0 1" range="-2.9 2.9"/>
              <geom type="ellipsoid" size="0.04 0.04 0.06" pos="0 0 0.04"/>
              <body name="link6" pos="0 0 0.1">
                <joint name="wrist_pitch" class="wrist" axis="0 1 0" range="-1.7 3.7"/>
                <geom type="mesh" mesh="hex_link" euler="0 -1.5708 0" density="300"
                      rgba="0.9 0.5 0.2 1"/>
                <body name="link7" pos="0 0 0.12">
                  <joint name="wrist_yaw" class="wrist" axis="0 0 1" range="-2.9 2.9"/>
                  <geom type="box" size="0.05 0.02 0.015" pos="0 0 0.015" rgba="0.25 0.25 0.3 1"/>
                  <site name="tip" pos="0 0 0.05"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="shoulder_yaw"/>
    <motor name="m2" joint="shoulder_pitch"/>
    <motor name="m3" joint="shoulder_roll"/>
    <motor name="m4" joint="elbow"/>
    <motor name="m5" joint="wrist_roll"/>
    <motor name="m6" joint="wrist_pitch"/>
    <motor name="m7" joint="wrist_yaw"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0.4 0 -1.2 0 0.8 0"/>
  </keyframe>
</mujoco>
