<!--
  harmonic-gait: the laboratory biped of Kovalchuk, Kulakov, Semenov (2011),
  as far as the paper tells (docs/method.md §7 and §11), the rest assumed here.

  Paper:   12 DOF, 2.2 m tall, 220 kg, feet 0.35 m apart, heavy body carrying
           the pump station and the computers, electro-hydraulic servo drives,
           force-torque sensors in the feet, rubber pads under the soles.

  Assumed dimensions (all in m; docs/method.md §7 / 11 defaults):
    sole centre -> ankle axes      0.12  (ankle pitch and ankle roll axes intersect)
    ankle -> knee (shank)          0.50
    knee  -> hip (thigh)           0.50  (hip yaw, roll, pitch axes intersect)
    hip axes -> body box bottom    0.04
    body box (x, y, z)             0.30 x 0.50 x 1.04
    hip centres, lateral           +-0.175 (sole centres 0.35 apart with vertical legs)
    foot box (x, y)                0.32 x 0.18, centred under the ankle
    rubber pad                     0.01 thick, full sole size
    => standing height with straight legs: 0.12 + 0.5 + 0.5 + 0.04 + 1.04 = 2.20

  Assumed masses (kg; inertias computed by MuJoCo from the geom shapes, uniform density):
    body "body" (box, pump station + computers)            152.0
    per leg: hip yaw link 2.5, hip roll link 3.5, thigh 11.0, shank 8.0,
             ankle link 2.0, foot 6.4, rubber pad 0.6      =  34.0
    total                                                  220.0

  Frames: x forward, y left, z up. The free-base origin is the midpoint between
  the hip centres. All joints are zero with the legs straight and the feet flat;
  positive hip pitch / ankle pitch swing the leg backward, positive knee bends it
  (valid knee range is [0, 2.3], so IK cannot flip the knee), positive hip roll /
  ankle roll move the foot toward +y.

  Sites "left_sole" / "right_sole": sole centre on the contact plane, z along the
  sole normal (into the foot), x toward the toes (docs/method.md, Conventions). They are in
  the pad bodies, so the force / torque sensors on them read the force and moment
  that the pad (hence the ground, minus 0.6 kg of pad) exerts on the foot, about
  the sole centre, in the sole frame (sign: see "sensor" below).

  Rubber pads: class "pad" is the only colliding geom class of the robot. Contact
  solref 0.008 s time constant, damping ratio 1 (critically damped, docs/method.md §11),
  solimp (0.9, 0.95, 0.001 m): about 1-2 mm of compression under the robot weight.
  The pads have priority 1, so their solref / solimp / friction win over the floor's.

  Drives: stiff position servos (docs/method.md §11): kp = 3e4 N m/rad, kv = 600 N m s/rad,
  torque limited to +-3000 N m, named after their joints. A servo-drive model (lag,
  limits) is built on top by the simulation. Joint armature 0.1 kg m^2 stands for the
  reflected inertia of the hydraulic drives and keeps the stiff loop well conditioned;
  use integrator implicitfast (set below) so that kv is integrated implicitly.

  No floor and no light here: the simulation adds its own scene (see lab_biped_scene.xml).
-->
<mujoco model="lab_biped">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <asset>
    <material name="body_mat" rgba="0.55 0.58 0.62 1"/>
    <material name="link_mat" rgba="0.85 0.45 0.15 1"/>
    <material name="joint_mat" rgba="0.2 0.2 0.22 1"/>
    <material name="foot_mat" rgba="0.35 0.37 0.4 1"/>
    <material name="pad_mat" rgba="0.08 0.08 0.08 1"/>
  </asset>

  <default>
    <default class="lab_biped">
      <joint type="hinge" armature="0.1" damping="2.0" limited="true"/>
      <geom contype="0" conaffinity="0" group="1" material="link_mat"/>
      <position kp="30000" kv="600" forcerange="-3000 3000" inheritrange="1"/>
      <site group="3" size="0.01" rgba="1 0.2 0.2 1"/>
      <default class="drive">
        <geom type="cylinder" size="0.055 0.05" material="joint_mat"/>
      </default>
      <default class="pad">
        <geom type="box" size="0.16 0.09 0.005" pos="0 0 0.005" mass="0.6" group="2"
              contype="1" conaffinity="1" condim="3" priority="1"
              friction="1.0 0.005 0.0001" solref="0.008 1" solimp="0.9 0.95 0.001"
              material="pad_mat"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- base height 1.12 m: straight legs, soles on z = 0 -->
    <body name="body" pos="0 0 1.12" childclass="lab_biped">
      <freejoint name="root"/>
      <geom name="body_box" type="box" size="0.15 0.25 0.52" pos="0 0 0.56" mass="152"
            material="body_mat"/>

      <!-- ================= left leg ================= -->
      <body name="left_hip_yaw_link" pos="0 0.175 0">
        <joint name="left_hip_yaw" axis="0 0 1" range="-0.6 0.6"/>
        <geom class="drive" name="left_hip_yaw_geom" pos="0 0 0.02" mass="2.5"/>
        <body name="left_hip_roll_link">
          <joint name="left_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
          <geom class="drive" name="left_hip_roll_geom" zaxis="1 0 0" mass="3.5"/>
          <body name="left_thigh">
            <joint name="left_hip_pitch" axis="0 1 0" range="-1.6 0.6"/>
            <geom name="left_thigh_geom" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.07"
                  mass="11"/>
            <body name="left_shank" pos="0 0 -0.5">
              <joint name="left_knee" axis="0 1 0" range="0 2.3"/>
              <geom name="left_shank_geom" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.055"
                    mass="8"/>
              <body name="left_ankle_link" pos="0 0 -0.5">
                <joint name="left_ankle_pitch" axis="0 1 0" range="-1.0 0.8"/>
                <geom class="drive" name="left_ankle_pitch_geom" zaxis="0 1 0"
                      size="0.045 0.045" mass="2"/>
                <body name="left_foot">
                  <joint name="left_ankle_roll" axis="1 0 0" range="-0.5 0.5"/>
                  <geom name="left_foot_geom" type="box" size="0.16 0.09 0.03" pos="0 0 -0.08"
                        mass="6.4" material="foot_mat"/>
                  <body name="left_sole_pad" pos="0 0 -0.12">
                    <geom class="pad" name="left_pad"/>
                    <site name="left_sole"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ================= right leg (mirror) ================= -->
      <body name="right_hip_yaw_link" pos="0 -0.175 0">
        <joint name="right_hip_yaw" axis="0 0 1" range="-0.6 0.6"/>
        <geom class="drive" name="right_hip_yaw_geom" pos="0 0 0.02" mass="2.5"/>
        <body name="right_hip_roll_link">
          <joint name="right_hip_roll" axis="1 0 0" range="-0.5 0.5"/>
          <geom class="drive" name="right_hip_roll_geom" zaxis="1 0 0" mass="3.5"/>
          <body name="right_thigh">
            <joint name="right_hip_pitch" axis="0 1 0" range="-1.6 0.6"/>
            <geom name="right_thigh_geom" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.07"
                  mass="11"/>
            <body name="right_shank" pos="0 0 -0.5">
              <joint name="right_knee" axis="0 1 0" range="0 2.3"/>
              <geom name="right_shank_geom" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.055"
                    mass="8"/>
              <body name="right_ankle_link" pos="0 0 -0.5">
                <joint name="right_ankle_pitch" axis="0 1 0" range="-1.0 0.8"/>
                <geom class="drive" name="right_ankle_pitch_geom" zaxis="0 1 0"
                      size="0.045 0.045" mass="2"/>
                <body name="right_foot">
                  <joint name="right_ankle_roll" axis="1 0 0" range="-0.5 0.5"/>
                  <geom name="right_foot_geom" type="box" size="0.16 0.09 0.03" pos="0 0 -0.08"
                        mass="6.4" material="foot_mat"/>
                  <body name="right_sole_pad" pos="0 0 -0.12">
                    <geom class="pad" name="right_pad"/>
                    <site name="right_sole"/>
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
    <position class="lab_biped" name="left_hip_yaw" joint="left_hip_yaw"/>
    <position class="lab_biped" name="left_hip_roll" joint="left_hip_roll"/>
    <position class="lab_biped" name="left_hip_pitch" joint="left_hip_pitch"/>
    <position class="lab_biped" name="left_knee" joint="left_knee"/>
    <position class="lab_biped" name="left_ankle_pitch" joint="left_ankle_pitch"/>
    <position class="lab_biped" name="left_ankle_roll" joint="left_ankle_roll"/>
    <position class="lab_biped" name="right_hip_yaw" joint="right_hip_yaw"/>
    <position class="lab_biped" name="right_hip_roll" joint="right_hip_roll"/>
    <position class="lab_biped" name="right_hip_pitch" joint="right_hip_pitch"/>
    <position class="lab_biped" name="right_knee" joint="right_knee"/>
    <position class="lab_biped" name="right_ankle_pitch" joint="right_ankle_pitch"/>
    <position class="lab_biped" name="right_ankle_roll" joint="right_ankle_roll"/>
  </actuator>

  <!--
    Foot force-torque sensors at the sole centres, in the sole frame. MuJoCo's
    force / torque sensors report the interaction between the site's body (the pad)
    and its parent (the foot) at the site; the sign is checked in tests/test_robot.py:
    standing on the floor, left_foot_force z is negative (about -m g / 2 for each foot);
    the ground reaction on the foot is therefore minus the reading (plus the pad weight).
  -->
  <sensor>
    <force name="left_foot_force" site="left_sole"/>
    <torque name="left_foot_torque" site="left_sole"/>
    <force name="right_foot_force" site="right_sole"/>
    <torque name="right_foot_torque" site="right_sole"/>
  </sensor>
</mujoco>
