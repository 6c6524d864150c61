# constant_command.yaml with the joint positions' loss weight x4 instead of x1 (the bound's front legs swing too
# little); every other weight as command-small's.
preset: command-small
constant_command_windows: true
state_weights: {base_xy: 8.0, base_linvel_xy: 4.0, base_angvel: 0.5, base_height: 0.5, roll_pitch: 0.5,
                base_linvel_z: 0.5, joint_position: 4.0}
