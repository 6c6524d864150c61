# + recovery data: a quarter of every batch from `dynaflow benchmark recovery-data` (states the shipped planner
# visits in the full grid, continued by the expert); run.sh passes it as --mix when the config has mix_fraction.
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
mix_fraction: 0.25
