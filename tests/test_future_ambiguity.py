"""benchmarks/future_ambiguity.py: futures that the first state fixes are not damped by averaging neighbours; futures
it does not fix are."""

import importlib.util

import numpy as np

from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import REPO_ROOT

spec = importlib.util.spec_from_file_location("future_ambiguity", REPO_ROOT / "benchmarks" / "future_ambiguity.py")
future_ambiguity = importlib.util.module_from_spec(spec)
spec.loader.exec_module(future_ambiguity)

N, T = 60, 80


def _data(phase_seen: bool):
    """Bound at 1.5 m/s; the front-right thigh swings at 3 Hz from a random phase per trajectory. With phase_seen
    the state holds the thigh's velocity too (so its angle and velocity fix the phase), else its angle alone
    leaves two phases open, rising and falling."""
    rng = np.random.default_rng(0)
    phase = rng.uniform(0, 2 * np.pi, N)
    t = 0.02 * np.arange(T)
    states = np.zeros((N, T, S.STATE_DIM))
    states[:, :, future_ambiguity.FR_THIGH] = 0.3 * np.sin(2 * np.pi * 3 * t[None] + phase[:, None])
    if phase_seen:
        states[:, :, S.JOINT_VEL.start + 1] = 0.3 * 2 * np.pi * 3 * np.cos(2 * np.pi * 3 * t[None] + phase[:, None])
    commands = np.tile([1.5, 0.0, 0.0], (N, T, 1))
    gait = np.ones((N, T), np.int32)
    return states, commands, gait


def _run(phase_seen):
    states, commands, gait = _data(phase_seen)
    std = np.full(S.STATE_DIM, 0.1)
    return future_ambiguity.ambiguity(states, commands, gait, std, 1, 1.5, 0, 50, 8, np.random.default_rng(1))


def test_a_future_the_state_fixes_keeps_its_swing_in_the_neighbours_mean():
    r = _run(phase_seen=True)
    assert r["ptp_mean"] / r["ptp_each"] > 0.95 and r["spread"] < 0.1 * r["random_pairs"]


def test_a_future_the_state_leaves_open_is_damped_in_the_neighbours_mean():
    r = _run(phase_seen=False)
    assert r["ptp_mean"] / r["ptp_each"] < 0.85 and r["spread"] > 0.3 * r["random_pairs"]
