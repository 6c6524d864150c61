# + initial-state perturbation at the DynaFlow authors' magnitudes (their public release).
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
