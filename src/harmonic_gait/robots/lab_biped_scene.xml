<!-- The laboratory biped on a flat floor with a light, for rendering and tests.
     The floor is z = 0; the robot starts with straight legs, soles on the floor. -->
<mujoco model="lab_biped_scene">
  <include file="lab_biped.xml"/>
  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <global azimuth="140" elevation="-15" offwidth="1280" offheight="720"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.7 0.7 0.68"
             width="512" height="512"/>
    <material name="floor_mat" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="sun" pos="2 -2 5" dir="-0.4 0.4 -1" directional="true"/>
    <geom name="floor" type="plane" size="20 20 0.1" material="floor_mat"
          contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"/>
    <camera name="side" pos="1.0 -5.5 1.3" xyaxes="1 0 0 0 0.2 1" mode="trackcom"/>
  </worldbody>
</mujoco>
