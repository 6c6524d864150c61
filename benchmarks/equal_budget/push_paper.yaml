# The paper's push grid (window x flow steps, 1000 trials per cell, <= 50 N for 0.1 s at t in [1, 2] s) with the
# equal-budget checkpoints of the Simulation Rollouts table (docs/evaluation.md), trained by run.sh.
trials: 1000
seed: 0
push:
  magnitude: [0.0, 50.0]
  direction_deg: [0.0, 360.0]
  start_time: [1.0, 2.0]
  duration: [0.1, 0.1]
grid:
  actions_per_plan: [1, 5, 10]
  flow_steps: [1, 2]
methods:
  dynaflow: runs/table31/dynaflow
  sa: runs/table31/sa
