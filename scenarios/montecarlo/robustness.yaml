# Robustness study of scenarios/push_recovery.yaml (trot at 1 m/s for 4 s): DynaFlow against SA-Rollout, one
# survival curve per disturbance. Not a scenario file: read by
#   dynaflow montecarlo scenarios/push_recovery.yaml --spec scenarios/montecarlo/robustness.yaml --backend batched
# Each sweep varies one disturbance with everything else nominal (no other push); trial i of every point shares
# its seed, so the points of a curve see the same per-trial draws (push directions, noise, payload offsets).
trials: 200
seed: 0
push: {magnitude: [0.0, 0.0]}   # no base push: each sweep alone
grid: {actions_per_plan: [5], flow_steps: [1]}
sweeps:
  push:                         # N, for 0.2 s at a random time in [1, 2] s, random horizontal direction
    disturbance: !Push {direction_deg: !Uniform {min: 0.0, max: 360.0}, start_time: !Uniform {min: 1.0, max: 2.0},
                        duration: 0.2}
    magnitude: [0, 50, 100, 150, 200]
  sensor_noise:                 # x a typical Go1 estimate error: encoders, IMU gyro and tilt, base velocity
    disturbance: !SensorNoise {joint_position_std: 0.01, joint_velocity_std: 0.2, gyro_std: 0.05, orientation_std: 0.01,
                               base_velocity_std: 0.05, joint_position_bias: !Uniform {min: -0.01, max: 0.01},
                               gyro_bias: !Uniform {min: -0.02, max: 0.02}, orientation_bias: !Uniform {min: -0.02, max: 0.02},
                               base_velocity_bias: !Uniform {min: -0.05, max: 0.05}}
    scale: [0, 1, 2, 4]
  latency:                      # control ticks (20 ms) from planner to motors, 5 % of commands dropped
    disturbance: !Latency {drop_probability: 0.05}
    actuation_ticks: [0, 1, 2, 4]
  motor_strength:               # every motor's torque factor
    disturbance: !MotorStrength {}
    strength: [1.0, 0.8, 0.6, 0.4]
  payload:                      # kg on the trunk, its centre of mass moved up to 5 cm / 3 cm (x / y)
    disturbance: !Payload {com_offset: [!Uniform {min: -0.05, max: 0.05}, !Uniform {min: -0.03, max: 0.03}, 0.0]}
    mass: [0, 2, 4, 6]
  joint_friction:               # x MuJoCo Playground's Go1 joint friction loss (0.3 N·m abduction and hip, 1.0 N·m knee),
    disturbance: !JointFriction {frictionloss: [0.3, 0.3, 1.0], armature: [0.005]}   # its rotor armature throughout
    scale: [0, 1, 2, 4]
methods:                        # the shipped checkpoints for now; retrained ones replace them in place
  dynaflow: models/checkpoints/dynaflow_go1
  sa: models/checkpoints/sa_go1
