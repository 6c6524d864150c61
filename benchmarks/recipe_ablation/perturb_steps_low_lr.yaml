# perturb_steps.yaml at a quarter of the learning rate: does a gentler fine-tune keep the bound?
preset: command-small
learning_rate: 5.0e-5
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
