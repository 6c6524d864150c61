"""The Go1's low-level command and state vectors as the plants and the hardware station exchange them.

Motor order FR, FL, RR, RL x (hip, thigh, calf), as the Unitree SDK's motor indices 0-11.
"""

LOW_CMD_SIZE = 60  # [q* (12), dq* (12), kp (12), kd (12), tau_ff (12)]
LOW_STATE_SIZE = 50  # [q (12), dq (12), tau (12), imu quat wxyz (4), gyro (3), accel (3), foot force (4)]
LOW_STATE = {
    "q": slice(0, 12), "dq": slice(12, 24), "tau": slice(24, 36), "quat": slice(36, 40),
    "gyro": slice(40, 43), "accel": slice(43, 46), "foot_force": slice(46, 50),
}
