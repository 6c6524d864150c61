# Closed-loop bound at 1.5 m/s, same receding-horizon scheme as trot_closed_loop.yaml.
description: DynaFlow bound at 1.5 m/s, receding horizon (25 Hz replanning, each action the mean of the last 2 plans')
duration: 6.0
random_seed: 0
robot: !MujocoGo1 {}
controller: !DynaFlow
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1, oscillation_gain: {bound: {front: 1.2}}}
  actions_per_plan: 2
  replan_period: 0.04
  ensemble_plans: 2
commands:
- {start_time: 0.0, gait: bound, velocity: [1.5, 0.0, 0.0], ramp_time: 1.0}
