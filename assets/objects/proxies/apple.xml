<!-- Apple: red lathe body with top/bottom dimples, brown stem, green leaf. Collision: one sphere.
     Body origin = centre of the resting bottom. -->
<mujoco model="apple">
  <asset>
    <mesh name="apple_body" file="meshes/apple_body.obj"/>
  </asset>
  <worldbody>
    <body name="apple">
      <freejoint name="apple_free"/>
      <inertial pos="0 0 0.036" mass="0.18" diaginertia="9.5e-5 9.5e-5 9.5e-5"/>
      <geom name="apple_body" type="mesh" mesh="apple_body" rgba="0.78 0.06 0.07 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="apple_stem" type="capsule" fromto="0 0 0.062 0.003 0.001 0.08" size="0.0022"
            rgba="0.36 0.22 0.1 1" contype="0" conaffinity="0" group="2"/>
      <geom name="apple_leaf" type="ellipsoid" size="0.013 0.0055 0.0012" pos="0.01 0.002 0.075"
            euler="0 -25 15" rgba="0.2 0.6 0.15 1" contype="0" conaffinity="0" group="2"/>
      <geom name="apple_collision" type="sphere" size="0.036" pos="0 0 0.036" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
