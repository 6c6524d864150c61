# Closed-loop gallop from the retargeted dog clip (docs/mocap.md, "Training DynaFlow on the gallop"):
# the Go1 starts at the clip's first state (mid-gallop at 3.37 m/s, lifted so no foot is in the floor)
# and DynaFlow, trained on that one clip with the gallop action scale, replans every tick and executes
# the mean of its last 4 plans' actions for the tick. Reads the clip and the checkpoint that
# `dynaflow mocap demo` makes (the marker data are CC BY-NC and not in the repository).
description: DynaFlow gallop at 3.37 m/s from the retargeted dog_run01 clip's first state
inputs_made_by: dynaflow mocap demo mocap/dog_run01_joint_pos.txt --out runs/gallop_mocap (docs/mocap.md)
duration: 10.0
random_seed: 0
robot: !MujocoGo1
  action_scale: gallop
  initial_state: {dataset: runs/gallop_mocap/gallop.npz, trajectory: 0, step: 0}
controller: !DynaFlow
  planner: {checkpoint: runs/gallop_mocap/dynaflow, flow_steps: 1}
  actions_per_plan: 1
  ensemble_plans: 4
commands:
- {start_time: 0.0, gait: gallop, velocity: [3.37, 0.0, 0.0]}
