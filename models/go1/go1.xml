<!--
  Unitree Go1, written for dynaflow_drake from the Go1's published parameters
  (models/go1/README.md gives the source of each number).
  Tuned for MJX gradients: the four foot spheres are the only colliding geoms, every other
  geom is visual only; Newton solver with one iteration (reverse-differentiable), few line
  search iterations, warm start off (the 37-d state qpos||qvel is then Markov), explicit
  Euler with the PD damping inside the actuator (clipped with the torque, as on the motor).
  kp, kd, timestep and torque limits are re-applied from dynaflow_drake.robot.Go1Config at
  load time; the values here are the defaults.
-->
<mujoco model="go1">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="0.01" integrator="Euler" iterations="1" ls_iterations="4" cone="pyramidal" impratio="10">
    <flag eulerdamp="disable" warmstart="disable"/>
  </option>

  <default>
    <default class="go1">
      <geom contype="0" conaffinity="0" condim="1" group="1" density="0"/>
      <joint armature="0.01" damping="0" frictionloss="0"/>
      <position kp="40" kv="0.7" forcerange="-23.7 23.7" inheritrange="1"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.863 0.863"/>
      </default>
      <default class="hip">
        <joint axis="0 1 0" range="-0.686 4.501"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.818 -0.888"/>
        <position forcerange="-35.55 35.55"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.023" pos="0 0 -0.213" contype="0" conaffinity="1" condim="3"
              friction="0.8 0.02 0.01" solimp="0.9 0.95 0.023" group="0" rgba="0.15 0.15 0.15 1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="dark" rgba="0.2 0.2 0.22 1"/>
    <material name="body" rgba="0.85 0.85 0.88 1"/>
  </asset>

  <worldbody>
    <body name="trunk" pos="0 0 0.3" childclass="go1">
      <freejoint name="root"/>
      <inertial mass="5.204" pos="0.0223 0.002 -0.0005" quat="-0.00342 0.7052 0.000107 0.7090"
                diaginertia="0.0716565 0.0630105 0.0168101"/>
      <geom name="trunk_visual" type="box" size="0.1881 0.0467 0.057" material="body"/>
      <geom name="head_visual" type="box" size="0.02 0.04 0.03" pos="0.2 0 0.01" material="dark"/>
      <site name="imu" pos="0 0 0"/>

      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial mass="0.68" pos="-0.0049166 0.00762615 -8.865e-05" quat="0.507341 0.514169 0.495027 0.482891" diaginertia="7.34064e-04 4.68438e-04 3.98719e-04"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" quat="1 1 0 0" material="dark"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial mass="1.009" pos="-0.00304722 0.019315 -0.0305004" quat="0.65243 -0.0272313 0.0775126 0.753383" diaginertia="4.78717e-03 4.60903e-03 7.09268e-04"/>
          <joint name="FR_thigh_joint" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.213" material="body"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial mass="0.195862" pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" diaginertia="1.49767e-03 1.48468e-03 3.58427e-05"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom type="capsule" size="0.011" fromto="0 0 0 0 0 -0.2" material="dark"/>
            <geom name="FR_foot" class="foot"/>
            <site name="FR_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial mass="0.68" pos="-0.0049166 -0.00762615 -8.865e-05" quat="0.482891 0.495027 0.514169 0.507341" diaginertia="7.34064e-04 4.68438e-04 3.98719e-04"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" quat="1 1 0 0" material="dark"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial mass="1.009" pos="-0.00304722 -0.019315 -0.0305004" quat="0.753383 0.0775126 -0.0272313 0.65243" diaginertia="4.78717e-03 4.60903e-03 7.09268e-04"/>
          <joint name="FL_thigh_joint" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.213" material="body"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial mass="0.195862" pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" diaginertia="1.49767e-03 1.48468e-03 3.58427e-05"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom type="capsule" size="0.011" fromto="0 0 0 0 0 -0.2" material="dark"/>
            <geom name="FL_foot" class="foot"/>
            <site name="FL_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial mass="0.68" pos="0.0049166 0.00762615 -8.865e-05" quat="0.495027 0.482891 0.507341 0.514169" diaginertia="7.34064e-04 4.68438e-04 3.98719e-04"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" quat="1 1 0 0" material="dark"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial mass="1.009" pos="-0.00304722 0.019315 -0.0305004" quat="0.65243 -0.0272313 0.0775126 0.753383" diaginertia="4.78717e-03 4.60903e-03 7.09268e-04"/>
          <joint name="RR_thigh_joint" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.213" material="body"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial mass="0.195862" pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" diaginertia="1.49767e-03 1.48468e-03 3.58427e-05"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom type="capsule" size="0.011" fromto="0 0 0 0 0 -0.2" material="dark"/>
            <geom name="RR_foot" class="foot"/>
            <site name="RR_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial mass="0.68" pos="0.0049166 -0.00762615 -8.865e-05" quat="0.514169 0.507341 0.482891 0.495027" diaginertia="7.34064e-04 4.68438e-04 3.98719e-04"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" quat="1 1 0 0" material="dark"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial mass="1.009" pos="-0.00304722 -0.019315 -0.0305004" quat="0.753383 0.0775126 -0.0272313 0.65243" diaginertia="4.78717e-03 4.60903e-03 7.09268e-04"/>
          <joint name="RL_thigh_joint" class="hip"/>
          <geom type="capsule" size="0.018" fromto="0 0 0 0 0 -0.213" material="body"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial mass="0.195862" pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592" diaginertia="1.49767e-03 1.48468e-03 3.58427e-05"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom type="capsule" size="0.011" fromto="0 0 0 0 0 -0.2" material="dark"/>
            <geom name="RL_foot" class="foot"/>
            <site name="RL_foot" pos="0 0 -0.213"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="hip"/>
    <position name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <position name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="hip"/>
    <position name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <position name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="hip"/>
    <position name="RR_calf" joint="RR_calf_joint" class="knee"/>
    <position name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="hip"/>
    <position name="RL_calf" joint="RL_calf_joint" class="knee"/>
  </actuator>
</mujoco>
