<!-- Overlapping base geoms, as gen3's collision meshes: the shoulder's capsule reaches into the
     base box at every pose, and the file has no <exclude> for them. The contact is counted and
     reported; plant.exclude_contacts = [["base", "shoulder"]] leaves it out. -->
<mujoco model="overlapping_base">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint damping="0.5" armature="0.02"/>
    <geom type="capsule" size="0.03" rgba="0.6 0.6 0.7 1"/>
    <motor ctrlrange="-1 1" gear="30"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0">
      <geom name="base_box" type="box" size="0.06 0.06 0.06" pos="0 0 0.06" rgba="0.3 0.3 0.3 1"/>
      <body name="shoulder" pos="0 0 0.1">
        <joint name="yaw" axis="0 0 1" range="-3 3"/>
        <geom name="shoulder_capsule" fromto="0 0 -0.05 0 0 0.15"/>
        <body name="upper" pos="0 0 0.15">
          <joint name="pitch" axis="0 1 0" range="-1.5 1.5"/>
          <geom name="upper_capsule" fromto="0 0 0 0.25 0 0"/>
          <site name="tip" pos="0.25 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="yaw"/>
    <motor joint="pitch"/>
  </actuator>
</mujoco>
