# Open loop: a 450-action (9 s) sequence built before the run by iterative sampling (each segment starts at the
# previous segment's last planned state and keeps its plan's first 12 actions), then executed with no replanning.
# Each segment's command keeps the chained plan on the straight line along the start heading (path_keeping: from
# the previous segment's planned end state; no measured state enters). path_keeping: null and actions_per_segment:
# null give the paper's figure's chain (the schedule's fixed command, 16-action segments).
# summary.json reports whether the base stays inside a 4 m long, 1 m wide corridor (planned and executed states).
description: DynaFlow open-loop chain, 450 actions (9 s) of trot at 0.5 m/s kept on a straight line, 4 m x 1 m corridor
duration: 9.0
random_seed: 0
robot: !MujocoGo1 {}
controller: !OpenLoopChain
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1}
  num_actions: 450
  actions_per_segment: 12
  path_keeping: {path: !StraightLine {}}
commands:
- {start_time: 0.0, gait: trot, velocity: [0.5, 0.0, 0.0], ramp_time: 1.0}
corridor: {length: 4.0, width: 1.0}
stop_on_failure: false
