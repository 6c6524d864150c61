# Closed-loop gallop from the retargeted dog clip (docs/mocap.md, "Training DynaFlow on the gallop"):
# the Go1 starts at the clip's first state (mid-gallop at 3.37 m/s, lifted so no foot is in the floor)
# and DynaFlow, trained on that one clip, replans every 5 actions. Needs data/gallop.npz and the
# checkpoint runs/gallop_mocap/dynaflow, both made by the commands in docs/mocap.md.
description: DynaFlow gallop at 3.37 m/s from the retargeted dog_run01 clip's first state
duration: 2.56
random_seed: 0
stop_on_failure: false
robot: !MujocoGo1
  initial_state: {dataset: data/gallop.npz, trajectory: 0, step: 0}
controller: !DynaFlow
  planner: {checkpoint: runs/gallop_mocap/dynaflow, flow_steps: 1}
  actions_per_plan: 5
commands:
- {start_time: 0.0, gait: gallop, velocity: [3.37, 0.0, 0.0]}
