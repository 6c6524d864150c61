# + roll and pitch weighted up inside our recipe (the authors' weights put the quaternion at 50 against 0.1 for
# joint velocities; ours had roll/pitch at 0.5): quaternion x, y x4 instead of x0.5; every other weight as
# command-small's.
preset: command-small
state_weights: {base_xy: 8.0, base_linvel_xy: 4.0, base_angvel: 0.5, base_height: 0.5, roll_pitch: 4.0,
                base_linvel_z: 0.5}
