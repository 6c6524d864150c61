# + heading and yaw rate weighted up inside our recipe (the authors' weights put quaternion 50 and yaw rate 20
# against joint velocities 0.1): quaternion w, z (the heading) x2 and yaw rate x4 instead of x1 and x0.5; every
# other weight as command-small's.
preset: command-small
state_weights: {base_xy: 8.0, base_linvel_xy: 4.0, base_angvel: 0.5, base_height: 0.5, roll_pitch: 0.5,
                base_linvel_z: 0.5, orientation: 2.0, yaw_rate: 4.0}
