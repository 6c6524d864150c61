# One push trial: trot at 1.0 m/s for 4 s; a 40 N lateral push on the trunk CoM for 0.5 s from t = 1.5 s.
# Failure criterion of the paper's push tests: base below 0.15 m or up-z below 0.5.
# (The Monte Carlo runner draws pushes as !Push {magnitude: !Uniform {min: 0, max: 50}, ...}.)
description: DynaFlow trot at 1.0 m/s with one 40 N lateral push (t = 1.5 s to 2.0 s)
duration: 4.0
random_seed: 0
failure: push
robot: !MujocoGo1 {}
controller: !DynaFlow
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1}
  actions_per_plan: 2
  replan_period: 0.04
  ensemble_plans: 2
commands:
- {start_time: 0.0, gait: trot, velocity: [1.0, 0.0, 0.0], ramp_time: 0.5}
disturbances:
- !Push {start_time: 1.5, duration: 0.5, magnitude: 40.0, direction_deg: 90.0}
