# The Monte Carlo tests' scenario: the Go1 holds its pose (no planner) while a trial's push acts.
description: hold pose under pushes
duration: 1.0
failure: push
robot: !MujocoGo1 {}
controller: !HoldPose {}
commands:
- {start_time: 0.0, gait: trot, velocity: [0.0, 0.0, 0.0]}
plots: false
visualization: {replay_html: false}
