<!-- Pear: 9.5 cm tall yellow-green pear (bulb + neck lathe mesh) with a brown stem.
     Collision: one sphere at the bulb. -->
<mujoco model="pear">
  <asset>
    <mesh name="pear_body" file="meshes/pear_body.obj"/>
  </asset>
  <worldbody>
    <body name="pear">
      <freejoint name="pear_free"/>
      <inertial pos="0 0 0.034" mass="0.17" diaginertia="9e-5 9e-5 7e-5"/>
      <geom name="pear_body" type="mesh" mesh="pear_body" rgba="0.66 0.8 0.2 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="pear_stem" type="capsule" fromto="0 0 0.093 0.004 0 0.11" size="0.0022"
            rgba="0.36 0.22 0.1 1" contype="0" conaffinity="0" group="2"/>
      <geom name="pear_collision" type="sphere" size="0.033" pos="0 0 0.033" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
