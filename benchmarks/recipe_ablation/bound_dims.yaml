# perturb_steps.yaml, with the authors' per-dimension weights (perturb_steps_dims.yaml) on the bound's windows
# only: the trot's windows keep our recipe's weights, whose trot tracks its speed.
preset: command-small
initial_state_noise: {joint_position: 0.05, base_linear_velocity: 0.1, base_angular_velocity: 0.25}
time_weights: [5.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.5]
gait_state_weights:
  bound: {base_position: 0.0735, base_xy: 0.0735, base_height: 0.0735, orientation: 3.67, roll_pitch: 3.67,
          joint_position: 0.735, base_velocity: 3.67, base_linvel: 3.67, base_linvel_xy: 3.67, base_linvel_z: 3.67,
          base_angvel: 0.367, yaw_rate: 1.47, joint_velocity: 0.00735}
