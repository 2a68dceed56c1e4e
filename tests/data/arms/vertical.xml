<!-- A two-link arm in the vertical x-z plane: the joint axes are horizontal (y), so gravity
     pulls in the arm's plane and each joint carries a torque that depends on the pose. -->
<mujoco model="vertical">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.5"/>
    <geom type="capsule" size="0.03" rgba="0.8 0.4 0.3 1"/>
  </default>
  <worldbody>
    <body name="upper" pos="0 0 1">
      <joint name="shoulder" range="-3 3"/>
      <geom fromto="0 0 0 0.4 0 0" mass="2"/>
      <body name="fore" pos="0.4 0 0">
        <joint name="elbow" range="-2.5 2.5"/>
        <geom fromto="0 0 0 0.35 0 0" mass="1"/>
        <site name="tip" pos="0.35 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-60 60"/>
    <motor joint="elbow" ctrlrange="-30 30"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="-0.6 0.9"/>
  </keyframe>
</mujoco>
