<!-- Flat-floor scene for the project's Go1. The floor is the only geom the feet collide with.
     Keyframe "home": the PD equilibrium reached by holding the nominal pose (0, 0.9, -1.8) per leg for
     6 s from base height 0.288 m (feet touching), x/y reset to 0. -->
<mujoco model="go1_scene">
  <include file="go1.xml"/>
  <statistic center="0 0 0.2" extent="1.0"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="1" conaffinity="0" condim="3"
          friction="0.8 0.02 0.01"/>
  </worldbody>
  <keyframe>
    <key name="home" qpos="0 0 0.2580 0.9999 -0.0011 -0.0147 0.0003 -0.0262 0.8676 -1.9168 0.0266 0.8674 -1.9198 -0.0454 0.8678 -1.9660 0.0461 0.8675 -1.9687"
         ctrl="0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8 0 0.9 -1.8"/>
  </keyframe>
</mujoco>
