# + gait-id dropout for 10 % of the windows (the authors' release).
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
gait_dropout: 0.1
