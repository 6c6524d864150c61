"""Plan-level path keeping (control.path_keeping): path errors on hand cases, the law's signs and limits, and a
toy chain whose plans follow only a third of the commanded yaw rate converging onto the line."""

import math

import numpy as np
import pytest

from dynaflow_drake.control.path_keeping import PathKeeper, SteeringGains, path_errors, wrap

GAINS = SteeringGains(heading_gain=4.0, lookahead=1.0, progress_gain=0.5, max_yaw_rate=0.8, max_speed_change=0.2)
LINE = np.array([[1.0, 0.0]])


def state(home, xy=(0.0, 0.0), yaw=0.0):
    x = np.array(home, dtype=float)
    x[:2], x[3:7] = xy, [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    return x


def test_path_errors_on_a_line_and_a_corner():
    line = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert path_errors(line, np.array([2.0, 0.3])) == pytest.approx((0.3, 0.0, 2.0))  # beyond the end: the line goes on
    assert path_errors(line, np.array([-1.0, -0.2])) == pytest.approx((-0.2, 0.0, -1.0))  # behind the start
    corner = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    assert path_errors(corner, np.array([2.5, 1.0])) == pytest.approx((-0.5, math.pi / 2, 3.0))  # right of the 2nd leg
    assert path_errors(corner, np.array([1.0, 0.2])) == pytest.approx((0.2, 0.0, 1.0))
    assert path_errors(corner, np.array([2.0, 5.0])) == pytest.approx((0.0, math.pi / 2, 7.0))
    assert wrap(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_the_law_steers_back_and_keeps_to_its_limits(home):
    x0 = state(home)
    keeper = PathKeeper(x0, LINE, GAINS, progress=lambda t: 0.0)
    cmd = np.array([0.0, 0.5, 0.1, 0.0])  # gait trot, v_x, v_y, omega_z
    left = keeper(0.0, cmd, state(home, (0.0, 0.2)))
    assert left[3] == pytest.approx(-4.0 * math.atan2(0.2, 1.0)) and left[[0, 2]].tolist() == [0.0, 0.1]
    assert keeper(0.0, cmd, state(home, yaw=0.1))[3] == pytest.approx(-0.4)  # heading left of the line: turn right
    assert keeper(0.0, cmd, state(home, (0.0, -5.0)))[3] == pytest.approx(0.8)  # far right: the yaw-rate limit
    aimed = keeper(0.0, cmd, state(home, (0.0, 0.2), yaw=-math.atan2(0.2, 1.0)))  # already heading at the aim point
    assert aimed[3] == pytest.approx(0.0, abs=1e-12)
    behind = PathKeeper(x0, LINE, GAINS, progress=lambda t: 0.2)
    assert behind(0.0, cmd, x0)[1] == pytest.approx(0.6)  # 0.2 m behind the schedule: + 0.5 * 0.2
    assert PathKeeper(x0, LINE, GAINS, progress=lambda t: 3.0)(0.0, cmd, x0)[1] == pytest.approx(0.7)
    ahead = PathKeeper(x0, LINE, GAINS, progress=lambda t: -3.0)
    assert ahead(0.0, np.array([0.0, 0.1, 0.0, 0.0]), x0)[1] == 0.0  # slowed by at most 0.2, never backwards


def test_the_start_frame_is_the_first_state():
    x0 = np.array(state(np.zeros(37), (1.0, 2.0), yaw=1.0))
    keeper = PathKeeper(x0, LINE, GAINS, progress=lambda t: 0.0)
    c, s = math.cos(1.0), math.sin(1.0)
    left = state(np.zeros(37), (1.0 - 0.2 * s, 2.0 + 0.2 * c), yaw=1.0)  # 0.2 m left of the start heading
    assert keeper(0.0, np.zeros(4), left)[3] == pytest.approx(-4.0 * math.atan2(0.2, 1.0))


def test_a_toy_chain_that_follows_a_third_of_the_yaw_command_converges(home):
    """Unicycle segments of 0.32 s at 0.5 m/s whose yaw rate is 0.35 x the commanded one, from 0.3 m left and 0.2 rad
    off: kept on the line to within 2 cm and 0.02 rad after 28 segments; with the schedule's command it drifts away."""
    def chain(steer):
        x, y, yaw = 0.0, 0.3, 0.2
        for j in range(28):
            cmd = np.array([0.0, 0.5, 0.0, 0.0])
            if steer is not None:
                cmd = steer(0.32 * j, cmd, state(home, (x, y), yaw))
            for _ in range(16):
                yaw += 0.35 * cmd[3] * 0.02
                x, y = x + cmd[1] * math.cos(yaw) * 0.02, y + cmd[1] * math.sin(yaw) * 0.02
        return x, y, yaw

    x, y, yaw = chain(PathKeeper(state(home), LINE, GAINS, progress=lambda t: 0.5 * t))
    assert abs(y) < 0.02 and abs(yaw) < 0.02 and x > 4.0
    assert chain(None)[1] > 1.0
