# The paper's pushes (<= 50 N for 0.1 s at t in [1, 2] s, 1000 trials per cell) replanning every tick (50 Hz, the
# authors' scheme), run with `--set controller.ensemble_plans=4` (each action the mean of the last 4 plans').
trials: 1000
seed: 0
push:
  magnitude: [0.0, 50.0]
  direction_deg: [0.0, 360.0]
  start_time: [1.0, 2.0]
  duration: [0.1, 0.1]
grid:
  actions_per_plan: [1]
  flow_steps: [1, 2]
methods:
  dynaflow: runs/table31/dynaflow
  sa: runs/table31/sa
