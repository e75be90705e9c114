<!-- Baseball: white sphere (also its collision geom) with a red seam tube. -->
<mujoco model="baseball">
  <asset>
    <mesh name="baseball_seam" file="meshes/baseball_seam.obj"/>
  </asset>
  <worldbody>
    <body name="baseball">
      <freejoint name="baseball_free"/>
      <inertial pos="0 0 0.0372" mass="0.145" diaginertia="8e-5 8e-5 8e-5"/>
      <geom name="baseball_body" type="sphere" size="0.0372" pos="0 0 0.0372" rgba="0.96 0.95 0.9 1"
            group="2" contype="2" conaffinity="7"/>
      <geom name="baseball_seam" type="mesh" mesh="baseball_seam" rgba="0.8 0.1 0.12 1"
            contype="0" conaffinity="0" group="2"/>
    </body>
  </worldbody>
</mujoco>
