# + per-dimension weights halfway (geometric mean, key by key) between the shipped recipe's and the authors'
# (perturb_steps_dims.yaml): theirs gave the fast bound and cost the trot's speed and the bound push.
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
state_weights: {base_position: 0.27, base_xy: 0.77, base_height: 0.19, orientation: 1.92, roll_pitch: 1.35,
                joint_position: 0.86, base_velocity: 1.92, base_linvel: 1.92, base_linvel_xy: 3.83, base_linvel_z: 1.35,
                base_angvel: 0.43, yaw_rate: 0.86, joint_velocity: 0.086}
