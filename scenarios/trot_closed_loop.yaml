# Closed-loop trot at 1.5 m/s: replan at 25 Hz (every 2 control ticks) and execute at each tick the mean of the
# last 2 plans' actions for it (temporal ensembling, docs/scenarios.md), with the shipped checkpoint. Each plan is
# conditioned on the command plus an integral of the trot's speed error (command feedback, docs/scenarios.md).
description: DynaFlow trot at 1.5 m/s, receding horizon (25 Hz replanning, each action the mean of the last 2 plans', command feedback)
duration: 6.0
random_seed: 0
robot: !MujocoGo1 {}
controller: !DynaFlow
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1}
  actions_per_plan: 2
  replan_period: 0.04
  ensemble_plans: 2
  latency_ticks: 0
  command_feedback: {gain: [1.0, 1.0, 1.0], band: [0.3, 0.3, 0.3], limit: [0.3, 0.3, 0.3], gaits: [trot]}
commands:
- {start_time: 0.0, gait: trot, velocity: [1.5, 0.0, 0.0], ramp_time: 1.0}
