<!-- Mug: 8.5 cm tall mustard-yellow cylinder with a C-shaped handle on +x. Collision: one box. -->
<mujoco model="mug">
  <asset>
    <mesh name="mug_body" file="meshes/mug_body.obj"/>
    <mesh name="mug_handle" file="meshes/mug_handle.obj"/>
  </asset>
  <worldbody>
    <body name="mug">
      <freejoint name="mug_free"/>
      <inertial pos="0.004 0 0.04" mass="0.3" diaginertia="2.5e-4 2.5e-4 1.8e-4"/>
      <geom name="mug_body" type="mesh" mesh="mug_body" rgba="0.93 0.7 0.1 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="mug_handle" type="mesh" mesh="mug_handle" rgba="0.93 0.7 0.1 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="mug_collision" type="box" size="0.028 0.028 0.0425" pos="0 0 0.0425" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
