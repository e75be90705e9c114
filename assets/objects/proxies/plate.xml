<!-- Plate: 12.4 cm wide, 1.6 cm tall white plate with a blue rim band. Collision: one flat box. -->
<mujoco model="plate">
  <asset>
    <mesh name="plate_body" file="meshes/plate_body.obj"/>
    <mesh name="plate_rim" file="meshes/plate_rim.obj"/>
  </asset>
  <worldbody>
    <body name="plate">
      <freejoint name="plate_free"/>
      <inertial pos="0 0 0.006" mass="0.3" diaginertia="2.5e-4 2.5e-4 5e-4"/>
      <geom name="plate_body" type="mesh" mesh="plate_body" rgba="0.96 0.96 0.94 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="plate_rim" type="mesh" mesh="plate_rim" rgba="0.15 0.3 0.75 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="plate_collision" type="box" size="0.048 0.048 0.0075" pos="0 0 0.0075" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
