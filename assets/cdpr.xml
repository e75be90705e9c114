<!--
  Four-cable suspended parallel robot (CDPR) over a table: spec/cdpr.md section 1.

  Cable i runs from the end-effector attach site `topcenter` over the top pulley `rotor{i}`
  (z = 1.309), down through `cable{i}_mid`, around the bottom pulley `bottom_rotor{i}` (1.309 m
  below) and out to the winch slider `winch{i}` 2 m radially outward. The cable is an inextensible
  spatial tendon: its upper length limit (4.235 m) is the only thing that makes it pull. Pulleys are
  visual-only cylinders (contype/conaffinity 0); the tendon wraps them through their sidesites.

  Geom groups: 0 world (floor, table), 1 robot visuals, 2 object visuals, 3 collision proxies (hidden:
  the batch renderer draws groups 0-2). Collision bits: 1 world, 2 objects, 4 gripper. World collides
  with objects, objects with each other and with the gripper; the robot never collides with itself or
  with the world.

  Objects (assets/objects/*.xml) are attached by mjx_cdpr.robot.build_model; the timestep and
  integrator below are the defaults build_model overrides from its arguments.
-->
<mujoco model="cdpr">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.01" integrator="implicitfast" iterations="10" ls_iterations="10"/>
  <visual>
    <global offwidth="640" offheight="480" fovy="45"/>
    <!-- Exposure: an upward surface gets ambient + headlight + sun + key = about 1.1 at nominal light
         intensity, so the table (0.72 0.56 0.4) and the objects stay below white in both cameras (1.7 before:
         the wrist camera saw a burnt-out table). -->
    <headlight ambient="0.25 0.25 0.25" diffuse="0.2 0.2 0.2" specular="0.05 0.05 0.05"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site group="4" size="0.005" rgba="0.9 0.9 0.1 1"/>
    <default class="rotor">
      <geom type="cylinder" size="0.025 0.05" zaxis="0 1 0" rgba="0.75 0.75 0.78 1"/>
    </default>
    <default class="frame">
      <geom type="capsule" size="0.012" rgba="0.55 0.57 0.6 1"/>
    </default>
    <default class="cable_site">
      <site size="0.004"/>
    </default>
    <default class="winch">
      <joint type="slide" axis="1 0 0" damping="5"/>
      <position kp="2400" kv="300" ctrlrange="-4.5 4.5"/>
    </default>
    <default class="cable">
      <!-- The margin makes the limit active at the limit itself (not only past it), so a cable reset
           exactly taut carries its load from the first step. -->
      <tendon limited="true" range="0 4.235" margin="1e-5" width="0.002" rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="ee">
      <geom rgba="0.25 0.25 0.28 1"/>
    </default>
    <default class="gripper_proxy">
      <geom group="3" contype="4" conaffinity="2" condim="3" friction="1.2 0.01 0.001" rgba="0.2 0.9 0.2 0.4"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 3" dir="0 0 -1" diffuse="0.4 0.4 0.4"
           specular="0.1 0.1 0.1" castshadow="false"/>
    <light name="key" pos="0.9 -1.3 2.4" dir="-0.33 0.48 -0.81" diffuse="0.3 0.3 0.28"
           specular="0.1 0.1 0.1" cutoff="60" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.05" rgba="0.46 0.48 0.5 1" group="0"
          contype="1" conaffinity="0"/>
    <geom name="table" type="box" pos="0 0 0.13" size="0.6 0.6 0.02" rgba="0.72 0.56 0.4 1"
          group="0" contype="1" conaffinity="0" friction="1 0.005 0.0001"/>
    <geom name="table_leg0" type="box" pos="0.55 0.55 0.055" size="0.025 0.025 0.055"
          rgba="0.45 0.33 0.22 1" group="0"/>
    <geom name="table_leg1" type="box" pos="-0.55 0.55 0.055" size="0.025 0.025 0.055"
          rgba="0.45 0.33 0.22 1" group="0"/>
    <geom name="table_leg2" type="box" pos="-0.55 -0.55 0.055" size="0.025 0.025 0.055"
          rgba="0.45 0.33 0.22 1" group="0"/>
    <geom name="table_leg3" type="box" pos="0.55 -0.55 0.055" size="0.025 0.025 0.055"
          rgba="0.45 0.33 0.22 1" group="0"/>
    <!-- The reference free camera: look-at (0, 0, 0.10), distance 1.5, azimuth 90, elevation -30. -->
    <camera name="overview" pos="0 -1.299038 0.85" xyaxes="1 0 0 0 0.5 0.866025" fovy="45"/>

    <!-- cable 0: local x points radially outward from the table centre through the anchor -->
    <frame name="cable0" pos="-0.535 -0.755 0" euler="0 0 -125.321740">
      <geom name="rotor0" class="rotor" pos="0 0 1.309"/>
      <site name="rotor0_side" class="cable_site" pos="0 0 1.369"/>
      <site name="cable0_mid" class="cable_site" pos="0 0 0.6545"/>
      <geom name="bottom_rotor0" class="rotor" pos="0 0 0"/>
      <site name="bottom_rotor0_side" class="cable_site" pos="-0.042426 0 -0.042426"/>
      <geom name="post0" class="frame" fromto="0.07 0 0 0.07 0 1.37"/>
      <geom name="bracket0" class="frame" fromto="0.07 0 1.309 0.0 0 1.309" size="0.008"/>
      <body name="winch0" pos="2.0 0 -0.025">
        <joint name="winch0" class="winch"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.004 0.004 0.004"/>
        <geom name="winch0_drum" type="box" size="0.06 0.05 0.05" pos="0 0 0.075" rgba="0.3 0.3 0.32 1"/>
        <site name="winch0" class="cable_site"/>
      </body>
    </frame>
    <!-- cable 1: local x points radially outward from the table centre through the anchor -->
    <frame name="cable1" pos="0.755 -0.525 0" euler="0 0 -34.813370">
      <geom name="rotor1" class="rotor" pos="0 0 1.309"/>
      <site name="rotor1_side" class="cable_site" pos="0 0 1.369"/>
      <site name="cable1_mid" class="cable_site" pos="0 0 0.6545"/>
      <geom name="bottom_rotor1" class="rotor" pos="0 0 0"/>
      <site name="bottom_rotor1_side" class="cable_site" pos="-0.042426 0 -0.042426"/>
      <geom name="post1" class="frame" fromto="0.07 0 0 0.07 0 1.37"/>
      <geom name="bracket1" class="frame" fromto="0.07 0 1.309 0.0 0 1.309" size="0.008"/>
      <body name="winch1" pos="2.0 0 -0.025">
        <joint name="winch1" class="winch"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.004 0.004 0.004"/>
        <geom name="winch1_drum" type="box" size="0.06 0.05 0.05" pos="0 0 0.075" rgba="0.3 0.3 0.32 1"/>
        <site name="winch1" class="cable_site"/>
      </body>
    </frame>
    <!-- cable 2: local x points radially outward from the table centre through the anchor -->
    <frame name="cable2" pos="0.535 0.755 0" euler="0 0 54.678260">
      <geom name="rotor2" class="rotor" pos="0 0 1.309"/>
      <site name="rotor2_side" class="cable_site" pos="0 0 1.369"/>
      <site name="cable2_mid" class="cable_site" pos="0 0 0.6545"/>
      <geom name="bottom_rotor2" class="rotor" pos="0 0 0"/>
      <site name="bottom_rotor2_side" class="cable_site" pos="-0.042426 0 -0.042426"/>
      <geom name="post2" class="frame" fromto="0.07 0 0 0.07 0 1.37"/>
      <geom name="bracket2" class="frame" fromto="0.07 0 1.309 0.0 0 1.309" size="0.008"/>
      <body name="winch2" pos="2.0 0 -0.025">
        <joint name="winch2" class="winch"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.004 0.004 0.004"/>
        <geom name="winch2_drum" type="box" size="0.06 0.05 0.05" pos="0 0 0.075" rgba="0.3 0.3 0.32 1"/>
        <site name="winch2" class="cable_site"/>
      </body>
    </frame>
    <!-- cable 3: local x points radially outward from the table centre through the anchor -->
    <frame name="cable3" pos="-0.755 0.525 0" euler="0 0 145.186630">
      <geom name="rotor3" class="rotor" pos="0 0 1.309"/>
      <site name="rotor3_side" class="cable_site" pos="0 0 1.369"/>
      <site name="cable3_mid" class="cable_site" pos="0 0 0.6545"/>
      <geom name="bottom_rotor3" class="rotor" pos="0 0 0"/>
      <site name="bottom_rotor3_side" class="cable_site" pos="-0.042426 0 -0.042426"/>
      <geom name="post3" class="frame" fromto="0.07 0 0 0.07 0 1.37"/>
      <geom name="bracket3" class="frame" fromto="0.07 0 1.309 0.0 0 1.309" size="0.008"/>
      <body name="winch3" pos="2.0 0 -0.025">
        <joint name="winch3" class="winch"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.004 0.004 0.004"/>
        <geom name="winch3_drum" type="box" size="0.06 0.05 0.05" pos="0 0 0.075" rgba="0.3 0.3 0.32 1"/>
        <site name="winch3" class="cable_site"/>
      </body>
    </frame>

    <!-- End-effector: free base hanging from `topcenter` -> yaw hinge -> ball stabiliser -> platform.
         The wrist camera sits beside the base housing at the stabilised platform's level + 0.07 m, so
         it looks down past the housing and yaw disc and sees the palm and fingers below it. -->
    <body name="ee" pos="0 0 0.4" childclass="ee">
      <joint name="ee_free" type="free" damping="3" armature="0.002"/>
      <inertial pos="0 0 0.015" mass="1.2" diaginertia="0.0011 0.0011 0.0012"/>
      <site name="topcenter" pos="0 0 0.08" size="0.006"/>
      <geom name="ee_housing" type="cylinder" size="0.04 0.03" pos="0 0 0.02" rgba="0.92 0.45 0.1 1"/>
      <geom name="ee_hub" type="cylinder" size="0.012 0.015" pos="0 0 0.065"/>
      <geom name="ee_eye" type="sphere" size="0.01" pos="0 0 0.08"/>
      <body name="ee_yaw" pos="0 0 -0.018">
        <joint name="ee_yaw" type="hinge" axis="0 0 1" range="-180 180" damping="0.4"/>
        <inertial pos="0 0 -0.01" mass="0.15" diaginertia="8e-5 8e-5 1.2e-4"/>
        <geom name="ee_yaw_disc" type="cylinder" size="0.035 0.006"/>
        <geom name="ee_yaw_mark" type="box" size="0.01 0.004 0.0062" pos="0.03 0 0" rgba="0.92 0.45 0.1 1"/>
        <geom name="ee_stem" type="capsule" fromto="0 0 -0.004 0 0 -0.048" size="0.007"/>
        <body name="ee_platform" pos="0 0 -0.052">
          <joint name="ee_stabiliser" type="ball" stiffness="80" damping="6"/>
          <inertial pos="0 0 -0.02" mass="0.35" diaginertia="2.5e-4 2.5e-4 3e-4"/>
          <camera name="wrist" pos="0.05 0 0.07" xyaxes="1 0 0 0 1 0" fovy="60"/>
          <geom name="ee_plate" type="box" size="0.018 0.018 0.004" pos="0 0 -0.004"/>
          <geom name="ee_palm" type="box" size="0.01 0.042 0.008" pos="0 0 -0.014" rgba="0.35 0.35 0.38 1"/>
          <geom name="ee_palm_collision" class="gripper_proxy" type="capsule" size="0.008 0.032"
                pos="0 0 -0.014" zaxis="0 1 0"/>
          <site name="gripper_center" pos="0 0 -0.045" size="0.005"/>
          <body name="finger_right" pos="0 0.007 -0.022">
            <joint name="finger_right" type="slide" axis="0 1 0" range="0 0.03" damping="4" armature="0.002"/>
            <inertial pos="0 0 -0.022" mass="0.02" diaginertia="4e-6 4e-6 2e-6"/>
            <geom name="finger_right" type="box" size="0.008 0.005 0.022" pos="0 0 -0.022"
                  rgba="0.85 0.85 0.88 1"/>
            <geom name="finger_right_collision" class="gripper_proxy" type="capsule" size="0.0055 0.0165"
                  pos="0 0 -0.022"/>
          </body>
          <body name="finger_left" pos="0 -0.007 -0.022">
            <joint name="finger_left" type="slide" axis="0 -1 0" range="0 0.03" damping="4" armature="0.002"/>
            <inertial pos="0 0 -0.022" mass="0.02" diaginertia="4e-6 4e-6 2e-6"/>
            <geom name="finger_left" type="box" size="0.008 0.005 0.022" pos="0 0 -0.022"
                  rgba="0.85 0.85 0.88 1"/>
            <geom name="finger_left_collision" class="gripper_proxy" type="capsule" size="0.0055 0.0165"
                  pos="0 0 -0.022"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="cable0" class="cable">
      <site site="topcenter"/>
      <geom geom="rotor0" sidesite="rotor0_side"/>
      <site site="cable0_mid"/>
      <geom geom="bottom_rotor0" sidesite="bottom_rotor0_side"/>
      <site site="winch0"/>
    </spatial>
    <spatial name="cable1" class="cable">
      <site site="topcenter"/>
      <geom geom="rotor1" sidesite="rotor1_side"/>
      <site site="cable1_mid"/>
      <geom geom="bottom_rotor1" sidesite="bottom_rotor1_side"/>
      <site site="winch1"/>
    </spatial>
    <spatial name="cable2" class="cable">
      <site site="topcenter"/>
      <geom geom="rotor2" sidesite="rotor2_side"/>
      <site site="cable2_mid"/>
      <geom geom="bottom_rotor2" sidesite="bottom_rotor2_side"/>
      <site site="winch2"/>
    </spatial>
    <spatial name="cable3" class="cable">
      <site site="topcenter"/>
      <geom geom="rotor3" sidesite="rotor3_side"/>
      <site site="cable3_mid"/>
      <geom geom="bottom_rotor3" sidesite="bottom_rotor3_side"/>
      <site site="winch3"/>
    </spatial>
  </tendon>

  <equality>
    <joint name="finger_coupling" joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <position name="winch0" class="winch" joint="winch0"/>
    <position name="winch1" class="winch" joint="winch1"/>
    <position name="winch2" class="winch" joint="winch2"/>
    <position name="winch3" class="winch" joint="winch3"/>
    <position name="yaw" joint="ee_yaw" kp="30" ctrlrange="-3.14159265 3.14159265"/>
    <position name="gripper" joint="finger_right" kp="300" ctrlrange="0 0.03"/>
  </actuator>
</mujoco>
