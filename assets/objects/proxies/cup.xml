<!-- Cup: 9 cm tall tapered teal beaker without a handle. Collision: one box. -->
<mujoco model="cup">
  <asset>
    <mesh name="cup_body" file="meshes/cup_body.obj"/>
  </asset>
  <worldbody>
    <body name="cup">
      <freejoint name="cup_free"/>
      <inertial pos="0 0 0.04" mass="0.12" diaginertia="1e-4 1e-4 6e-5"/>
      <geom name="cup_body" type="mesh" mesh="cup_body" rgba="0.1 0.66 0.62 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="cup_collision" type="box" size="0.025 0.025 0.046" pos="0 0 0.046" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
