# + joint velocities weighted down inside our recipe (the authors' weights put them at 0.1 against 10 for joint
# positions and 50 for the base's velocity and orientation): joint velocities x0.1 instead of x1; every other
# weight as command-small's.
preset: command-small
state_weights: {base_xy: 8.0, base_linvel_xy: 4.0, base_angvel: 0.5, base_height: 0.5, roll_pitch: 0.5,
                base_linvel_z: 0.5, joint_velocity: 0.1}
