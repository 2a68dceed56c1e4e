<!-- Included by included.xml: the three links of the arm. -->
<mujocoinclude>
  <body name="l1" pos="0 0 0.05">
    <joint name="j1" axis="0 0 1"/>
    <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03"/>
    <body name="l2" pos="0.2 0 0">
      <joint name="j2" axis="0 0 1"/>
      <geom type="box" pos="0.075 0 0" size="0.075 0.015 0.015"/>
      <body name="l3" pos="0.15 0 0">
        <joint name="j3" axis="0 0 1"/>
        <geom type="cylinder" fromto="0 0 0 0.1 0 0" size="0.02"/>
        <site name="tip" pos="0.1 0 0"/>
      </body>
    </body>
  </body>
</mujocoinclude>
