# perturb_steps.yaml with the initial-state perturbation three times the authors' magnitudes: does steering back
# from larger deviations hold the fast bound?
preset: command-small
initial_state_noise: {joint_position: 0.15, base_linear_velocity: 0.3, base_angular_velocity: 0.75}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
