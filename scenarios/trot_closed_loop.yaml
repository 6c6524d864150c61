# Closed-loop trot at 1.5 m/s (the paper's deployment scheme): replan at 10 Hz, execute the first
# 5 actions of each 16-action plan, with the shipped checkpoint (controller.planner.checkpoint).
description: DynaFlow trot at 1.5 m/s, receding horizon (10 Hz replanning, 5 actions per plan)
duration: 6.0
random_seed: 0
robot: !MujocoGo1 {}
controller: !DynaFlow
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1}
  actions_per_plan: 5
  replan_period: 0.1
  latency_ticks: 0
commands:
- {start_time: 0.0, gait: trot, velocity: [1.5, 0.0, 0.0], ramp_time: 1.0}
