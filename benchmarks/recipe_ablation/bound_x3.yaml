# perturb_steps.yaml with the bound's windows weighted 3x (our recipe's weights, times 3): does the bound's share
# of the loss hold the fast bound?
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
gait_state_weights:
  bound: {base_position: 3.0, orientation: 3.0, joint_position: 3.0, base_velocity: 3.0, joint_velocity: 3.0,
          base_xy: 24.0, base_linvel_xy: 12.0, base_angvel: 1.5, base_height: 1.5, roll_pitch: 1.5, base_linvel_z: 1.5}
