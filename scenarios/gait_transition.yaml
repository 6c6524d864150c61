# Trot, then switch to bound at t = 4 s, both at 1.5 m/s (the shipped planner's data switched gaits only at v_x <= 1 m/s).
description: DynaFlow gait transition trot -> bound at 1.5 m/s (switch at t = 4 s)
duration: 8.0
random_seed: 0
robot: !MujocoGo1 {}
controller: !DynaFlow
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1, oscillation_gain: {bound: {front: 1.2}}}
  actions_per_plan: 2
  replan_period: 0.04
  ensemble_plans: 2
commands:
- {start_time: 0.0, gait: trot, velocity: [1.5, 0.0, 0.0], ramp_time: 1.0}
- {start_time: 4.0, gait: bound, velocity: [1.5, 0.0, 0.0]}
