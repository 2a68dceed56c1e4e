<!-- A three-link planar arm whose bodies come from an <include>, resolved next to this file. -->
<mujoco model="included">
  <compiler angle="radian"/>
  <option timestep="0.0005" gravity="0 0 -9.81"/>
  <default>
    <joint damping="0.05" type="hinge"/>
    <geom density="4000" contype="0" conaffinity="0" rgba="0.4 0.6 0.8 1"/>
  </default>
  <worldbody>
    <include file="parts/links.xml"/>
  </worldbody>
  <actuator>
    <motor joint="j1" gear="10" ctrlrange="-5 5"/>
    <motor joint="j2" forcerange="-20 20" forcelimited="true"/>
    <motor joint="j3" gear="2"/>
  </actuator>
</mujoco>
