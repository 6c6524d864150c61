# The paper's pushes (<= 50 N for 0.1 s at t in [1, 2] s, 1000 trials per cell) at the shipped scenarios' setting:
# run with `--set controller.ensemble_plans=2` (each action the mean of the last 2 plans'). Checkpoints: run.sh.
trials: 1000
seed: 0
push:
  magnitude: [0.0, 50.0]
  direction_deg: [0.0, 360.0]
  start_time: [1.0, 2.0]
  duration: [0.1, 0.1]
grid:
  actions_per_plan: [2, 5]
  flow_steps: [1]
methods:
  dynaflow: runs/table31/dynaflow
  sa: runs/table31/sa
