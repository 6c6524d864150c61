# DynaFlow trot on the Go1 hardware interface, in real time. Read docs/hardware.md (network setup,
# safety checklist) first. Without a robot: `dynaflow emulate --port 8007` in another terminal, then
#   dynaflow run scenarios/hardware_trot.yaml --set robot.robot_ip=127.0.0.1
description: DynaFlow trot on the Go1 hardware interface (real time; robot or emulator)
duration: 10.0
target_realtime_rate: 1.0
robot: !Go1Hardware {}
controller: !DynaFlow
  planner: {checkpoint: models/checkpoints/dynaflow_go1, flow_steps: 1}
  actions_per_plan: 2
  ensemble_plans: 2
commands:
- {start_time: 0.0, gait: trot, velocity: [0.0, 0.0, 0.0]}
- {start_time: 2.0, gait: trot, velocity: [0.5, 0.0, 0.0], ramp_time: 2.0}
