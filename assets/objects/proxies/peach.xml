<!-- Peach: round orange-pink lathe body, short stem and a green leaf. Collision: one sphere. -->
<mujoco model="peach">
  <asset>
    <mesh name="peach_body" file="meshes/peach_body.obj"/>
  </asset>
  <worldbody>
    <body name="peach">
      <freejoint name="peach_free"/>
      <inertial pos="0 0 0.034" mass="0.15" diaginertia="7.5e-5 7.5e-5 7.5e-5"/>
      <geom name="peach_body" type="mesh" mesh="peach_body" rgba="1.0 0.6 0.38 1"
            contype="0" conaffinity="0" group="2"/>
      <geom name="peach_blush" type="ellipsoid" size="0.024 0.024 0.02" pos="0.016 0.0 0.036"
            rgba="0.9 0.3 0.2 1" contype="0" conaffinity="0" group="2"/>
      <geom name="peach_stem" type="capsule" fromto="0 0 0.064 0 0.001 0.072" size="0.002"
            rgba="0.36 0.22 0.1 1" contype="0" conaffinity="0" group="2"/>
      <geom name="peach_leaf" type="ellipsoid" size="0.016 0.006 0.0012" pos="-0.012 0.003 0.07"
            euler="0 20 -20" rgba="0.25 0.55 0.15 1" contype="0" conaffinity="0" group="2"/>
      <geom name="peach_collision" type="sphere" size="0.035" pos="0 0 0.035" group="3"
            contype="2" conaffinity="7" rgba="1 0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
