# + the authors' per-dimension weights instead of ours (their ratios: base xyz 1, quaternion 50, joint
# positions 10, base linear velocity 50, base angular velocity 5 / 5 / 20, joint velocities 0.1), divided by
# their mean over the 37 dimensions (13.6) so that the loss keeps its scale under the gradient clip.
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
state_weights: {base_position: 0.0735, base_xy: 0.0735, base_height: 0.0735, orientation: 3.67, roll_pitch: 3.67,
                joint_position: 0.735, base_velocity: 3.67, base_linvel: 3.67, base_linvel_xy: 3.67, base_linvel_z: 3.67,
                base_angvel: 0.367, yaw_rate: 1.47, joint_velocity: 0.00735}
