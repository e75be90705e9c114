<!-- Bowl: 12 cm wide, 5 cm tall blue bowl (lathe mesh with foot ring). Collision: one flat box. -->
<mujoco model="bowl">
  <asset>
    <mesh name="bowl_body" file="meshes/bowl_body.obj"/>
  </asset>
  <worldbody>
    <body name="bowl">
      <freejoint name="bowl_free"/>
      <inertial pos="0 0 0.02" mass="0.25" diaginertia="3e-4 3e-4 5e-4"/>
      <geom name="bowl_body" type="mesh" mesh="bowl_body" rgba="0.15 0.35 0.8 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="bowl_collision" type="box" size="0.045 0.045 0.026" pos="0 0 0.026" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
