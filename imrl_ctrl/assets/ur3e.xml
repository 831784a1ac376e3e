<!--
  UR3e with a feeding spoon, authored from Universal Robots' published DH parameters
  (d1 0.15185, a2 -0.24355, a3 -0.2132, d4 0.13105, d5 0.08535, d6 0.0921 [m];
  alpha pi/2, 0, 0, pi/2, -pi/2, 0) and link masses (1.98, 3.4445, 1.437, 0.871, 0.805, 0.261 kg).

  Each link body sits at DH frame i-1 and its joint turns about that frame's z axis, so the
  zero configuration and the joint directions are those of the real controller, and the
  world frame is the UR base frame. A child's pos/quat is the DH offset Tz(d) Tx(a) Rx(alpha).
  The flange site tool0 is DH frame 6 (z out of the flange), as in UR's ur_description.

  Joint tracking: like servoJ on a UR, a stiff PD position servo per joint
  (kp on position, kv on velocity error with the setpoint's velocity as feed-forward) with
  gravity compensated (gravcomp=1 on every moving body, applied through the actuators).
  Collision groups (contype / conaffinity): environment 1 / 6, food 2 / 7, robot 4 / 3,
  so the robot never collides with itself but does with table, bowl and food.
-->
<mujoco model="ur3e_spoon">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ur3e">
      <joint axis="0 0 1" range="-6.283185 6.283185" armature="0.05" damping="0.5" actuatorgravcomp="true"/>
      <default class="link">
        <geom type="capsule" contype="4" conaffinity="3" condim="3" friction="0.6 0.005 0.0001"
              rgba="0.62 0.66 0.70 1" group="2" density="0"/>
      </default>
      <default class="spoon">
        <geom type="box" contype="4" conaffinity="3" condim="3" friction="0.4 0.005 0.0001"
              rgba="0.82 0.83 0.86 1" group="2" density="0"
              solref="0.005 1" solimp="0.95 0.99 0.001"/>
      </default>
      <!-- big joints: UR3e size-2 joints, 56 N m; wrists 12 N m (28 N m elbow) -->
      <default class="servo_big">
        <position kp="2500" kv="0" forcerange="-56 56"/>
      </default>
      <default class="servo_elbow">
        <position kp="2000" kv="0" forcerange="-28 28"/>
      </default>
      <default class="servo_wrist">
        <position kp="600" kv="0" forcerange="-12 12"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="ur3e">
      <geom name="base_geom" type="cylinder" size="0.045 0.043" pos="0 0 0.043" contype="0" conaffinity="0"
            rgba="0.3 0.32 0.35 1" group="2" density="0"/>
      <body name="shoulder_link" gravcomp="1">
        <inertial pos="0 0 0.12" mass="1.98" diaginertia="0.00364 0.00364 0.00293"/>
        <joint name="shoulder_pan_joint"/>
        <geom name="shoulder_geom" class="link" size="0.045" fromto="0 0 0.09 0 0 0.15185"/>
        <body name="upper_arm_link" pos="0 0 0.15185" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
          <inertial pos="-0.121775 0 0.12" mass="3.4445" diaginertia="0.00287 0.0213 0.0213"/>
          <joint name="shoulder_lift_joint"/>
          <geom name="shoulder_housing_geom" class="link" size="0.045" fromto="0 0 0.03 0 0 0.12"/>
          <geom name="upper_arm_geom" class="link" size="0.04" fromto="-0.04 0 0.12 -0.21 0 0.12"/>
          <body name="forearm_link" pos="-0.24355 0 0" gravcomp="1">
            <inertial pos="-0.1066 0 0.027" mass="1.437" diaginertia="0.00108 0.00654 0.00654"/>
            <joint name="elbow_joint"/>
            <geom name="elbow_geom" class="link" size="0.038" fromto="0 0 0.115 0 0 0.03"/>
            <geom name="forearm_geom" class="link" size="0.032" fromto="-0.03 0 0.027 -0.19 0 0.027"/>
            <body name="wrist_1_link" pos="-0.2132 0 0" gravcomp="1">
              <inertial pos="0 0 0.1" mass="0.871" diaginertia="0.000405 0.000405 0.000365"/>
              <joint name="wrist_1_joint"/>
              <geom name="wrist_1_geom" class="link" size="0.032" fromto="0 0 0.03 0 0 0.10"/>
              <body name="wrist_2_link" pos="0 0 0.13105" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
                <inertial pos="0 0 0.05" mass="0.805" diaginertia="0.000375 0.000375 0.000339"/>
                <joint name="wrist_2_joint"/>
                <geom name="wrist_2_geom" class="link" size="0.032" fromto="0 0 0.005 0 0 0.06"/>
                <body name="wrist_3_link" pos="0 0 0.08535" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                  <inertial pos="0 0 0.07" mass="0.261" diaginertia="0.000125 0.000125 0.000152"/>
                  <joint name="wrist_3_joint"/>
                  <geom name="wrist_3_geom" class="link" type="cylinder" size="0.032 0.014" pos="0 0 0.075"/>
                  <site name="tool0" pos="0 0 0.0921" size="0.005" rgba="1 0 0 1" group="4"/>
                  <!--
                    Spoon: handle along tool0 z (spoon frame = tool0 frame), dish at its end in body
                    spoon_dish: bottom surface at x = 0, bottom normal +x ("spoon up"), forward +z.
                    Dish inside 43 x 38 x 9.5 mm (15.5 ml, a tablespoon); front lip 3.5 mm high so food slides in.
                  -->
                  <body name="spoon" pos="0 0 0.0921" gravcomp="1">
                    <inertial pos="0 0 0.08" mass="0.06" diaginertia="0.0001 0.0001 0.00001"/>
                    <geom name="spoon_mount" class="spoon" size="0.016 0.016 0.008" pos="0 0 0.008"/>
                    <geom name="spoon_handle" class="spoon" size="0.0025 0.007 0.055" pos="0.0 0 0.071"/>
                    <!-- the dish is bent 50 deg "up" from the handle (rotation about tool0 y), as on
                         angled feeding spoons: with the handle 50 deg below horizontal it is level,
                         and the handle clears the bowl's rim while the dish is deep in the food -->
                    <body name="spoon_dish" pos="0 0 0.126" quat="0.9063077870366499 0 0.42261826174069944 0">
                      <geom name="spoon_bottom" class="spoon" size="0.00075 0.0205 0.0215" pos="-0.00075 0 0.0215"/>
                      <geom name="spoon_back" class="spoon" size="0.005 0.0205 0.00075" pos="0.0045 0 -0.00075"/>
                      <geom name="spoon_left" class="spoon" size="0.005 0.00075 0.0215" pos="0.0045 0.01975 0.0215"/>
                      <geom name="spoon_right" class="spoon" size="0.005 0.00075 0.0215" pos="0.0045 -0.01975 0.0215"/>
                      <geom name="spoon_lip" class="spoon" size="0.002 0.0205 0.00075" pos="0.0015 0 0.04375"/>
                      <site name="spoon_tip" pos="0 0 0.0445" size="0.003" rgba="0 1 0 1" group="4"/>
                      <site name="spoon_dish_center" pos="0.00475 0 0.0215" size="0.003" rgba="0 0 1 1" group="4"/>
                    </body>
                    <camera name="wrist_cam" pos="0.05 0 0.0" xyaxes="0 1 0 0.972 0 0.233" fovy="70"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="shoulder_pan_pos" joint="shoulder_pan_joint" class="servo_big"/>
    <position name="shoulder_lift_pos" joint="shoulder_lift_joint" class="servo_big"/>
    <position name="elbow_pos" joint="elbow_joint" class="servo_elbow"/>
    <position name="wrist_1_pos" joint="wrist_1_joint" class="servo_wrist"/>
    <position name="wrist_2_pos" joint="wrist_2_joint" class="servo_wrist"/>
    <position name="wrist_3_pos" joint="wrist_3_joint" class="servo_wrist"/>
    <velocity name="shoulder_pan_vel" joint="shoulder_pan_joint" kv="90" forcerange="-56 56"/>
    <velocity name="shoulder_lift_vel" joint="shoulder_lift_joint" kv="90" forcerange="-56 56"/>
    <velocity name="elbow_vel" joint="elbow_joint" kv="60" forcerange="-28 28"/>
    <velocity name="wrist_1_vel" joint="wrist_1_joint" kv="12" forcerange="-12 12"/>
    <velocity name="wrist_2_vel" joint="wrist_2_joint" kv="12" forcerange="-12 12"/>
    <velocity name="wrist_3_vel" joint="wrist_3_joint" kv="12" forcerange="-12 12"/>
  </actuator>
</mujoco>
