"""Diagnostics of retargeted motion: foot clearance/penetration, pitch, contact sequence, plot, meshcat replay,
and the SAE (inverse dynamics under Φ) that separates feasible from infeasible transitions."""

import base64
import re
from pathlib import Path

import numpy as np
import pytest

from dynaflow_drake.data import mocap_diagnostics as D
from dynaflow_drake.data.mocap import PoseClip, poses_to_states
from dynaflow_drake.data.dataset import save_dataset
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import LEGS

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"
RUN01 = MOCAP / "dog_run01_joint_pos.txt"
needs_mocap = pytest.mark.skipif(not RUN01.is_file(), reason=f"dog mocap data not found at {MOCAP} (CC BY-NC, not in the repo)")


def test_clearance_follows_the_base_height(cfg, home):
    x = np.stack([home, home, home])
    x[1, 2] += 0.1
    x[2, 2] -= 0.03
    c = D.foot_clearance(cfg, x)
    assert c.shape == (3, 4)
    assert np.abs(c[0]).max() < 0.01  # the home pose stands on the floor (soft contact: slightly in)
    np.testing.assert_allclose(c[1] - c[0], 0.1, atol=1e-12)
    ser = D.series(cfg, x)
    np.testing.assert_allclose(ser["penetration"][2], 0.03 - c[0].min(), atol=1e-12)
    assert ser["penetration"][1] == 0.0
    assert ser["contacts"][0].all() and not ser["contacts"][1].any()


def test_touchdown_order():
    contacts = np.zeros((6, 4), bool)
    contacts[0, 0] = True  # in contact from the start: not a touchdown
    contacts[2:, 2] = True
    contacts[3:, 3] = True
    contacts[4:, 1] = True
    contacts[5, 0] = True
    assert D.touchdowns(contacts) == [(2, "RR"), (3, "RL"), (4, "FL"), (5, "FR")]


def _pitching_states(cfg, home, amp_deg, n=60):
    t = np.arange(n) * cfg.control_dt
    theta = np.radians(amp_deg) * np.sin(2 * np.pi * 2.0 * t)
    quat = np.stack([np.cos(theta / 2), 0 * t, np.sin(theta / 2), 0 * t], 1)
    clip = PoseClip(np.tile(home[:3] + [0, 0, 0.05], (n, 1)), quat, np.tile(home[S.JOINT_POS], (n, 1)), cfg.control_dt, "pitch")
    return poses_to_states(clip)


def test_pitch_oscillation_is_reported_peak_to_peak(cfg, home):
    x = _pitching_states(cfg, home, 15.0)
    s = D.summarize(D.series(cfg, x))
    assert s["pitch"]["peak_to_peak_deg"] == pytest.approx(30.0, abs=0.2)
    assert s["n_steps"] == 60 and s["sae"] is None
    assert set(s["contacts"]["duty_factor"]) == set(LEGS)


def test_plot_and_replay_are_written(cfg, home, tmp_path):
    x = _pitching_states(cfg, home, 10.0, n=20)
    ser = D.series(cfg, x)
    ser["sae"] = np.linspace(0, 1, len(x) - 1)
    D.plot_diagnostics(ser, tmp_path / "d.png", "test")
    assert (tmp_path / "d.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    D.write_replay(cfg, x, tmp_path / "r.html")
    html = (tmp_path / "r.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html")
    # The scene and its animation are embedded as base64 msgpack meshcat commands.
    commands = [base64.b64decode(c) for c in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)]
    assert any(b"trunk_visual" in c for c in commands)
    animation = [c for c in commands if b"set_animation" in c]
    assert len(animation) == 1
    keyframes = animation[0].count(b"\xa4time")  # one per frame, track (position, quaternion) and moving body
    assert keyframes >= 2 * len(x) and keyframes % len(x) == 0
    assert not list(tmp_path.glob(".*.tmp"))


@needs_mocap
def test_mocap_info_command_on_the_gallop(cfg, tmp_path, capsys):
    import json

    from dynaflow_drake.cli import main
    from dynaflow_drake.data.retarget import retarget_file

    ds, _ = retarget_file(RUN01, cfg, start=0, end=154, progress=False)
    path = tmp_path / "gallop.npz"
    save_dataset(path, ds)
    capsys.readouterr()
    assert main(["mocap", "info", str(path), "--no-sae", "--json", "--plot", str(tmp_path / "g.png")]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["n_steps"] == 128 and s["duration_s"] == pytest.approx(2.54)
    assert 0.005 < s["penetration"]["max_m"] < 0.06  # retargeting leaves the feet in the floor
    assert 20.0 < s["pitch"]["peak_to_peak_deg"] < 40.0
    # The rotary gallop of the dog: hind right, hind left, fore left, fore right.
    assert s["contacts"]["touchdown_sequence"].startswith("RR RL FL FR RR RL FL FR")
    assert 0.05 < s["contacts"]["flight_fraction"] < 0.3
    assert (tmp_path / "g.png").is_file()
    assert main(["mocap", "replay", str(path), "--out", str(tmp_path / "g.html"), "--trajectory", "1"]) == 2


@pytest.mark.slow
def test_sae_separates_feasible_from_infeasible_transitions(cfg, home):
    """32 transitions = 16 from a MuJoCo rollout of smooth actions and 16 of them with +3 m/s of forward
    velocity added to the next state (150 m/s^2 on the whole robot, out of the actuators' reach)."""
    from dynaflow_drake.eval.sae import RESTARTS, sae, solve_inverse_dynamics
    from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

    sim = MujocoRollout(cfg)
    t = np.arange(17)[:, None]
    phase = np.array([0, 0, 0, np.pi, np.pi, np.pi, np.pi, np.pi, np.pi, 0, 0, 0])
    U = 0.6 * np.sin(2 * np.pi * t / 8 + phase) * np.array([0.3, 1, 1] * 4)
    X = np.concatenate([home[None], sim.rollout(home, U)])
    x, x_next = X[:16], X[1:17].copy()
    bad = x_next.copy()
    bad[:, S.BASE_LINVEL.start] += 3.0
    u, r = solve_inverse_dynamics(cfg, np.concatenate([x, x]), np.concatenate([x_next, bad]), restarts=RESTARTS)
    assert u.shape == (32, 12) and (np.abs(u) <= 1).all()
    feasible, infeasible = r[:16], r[16:]
    assert np.median(feasible) < 0.1, feasible
    assert infeasible.min() > 2.0, infeasible
    # The residual is what the actions really do (MuJoCo C replay; MJX float32 differs by ~1e-4). An infeasible
    # target drives the solver to hard contacts, where float32 MJX and float64 C part by up to ~2 (measured on
    # an AMD EPYC): there the replay only has to stay infeasible too.
    replay = np.linalg.norm(np.stack([sim.step(a, b) for a, b in zip(np.concatenate([x, x]), u)]) - np.concatenate([x_next, bad]), axis=1)
    np.testing.assert_allclose(replay[:16], feasible, atol=2e-3)
    assert replay[16:].min() > 2.0, replay[16:]
    # sae() on trajectories (N, T, 37): per-transition values shaped (N, T-1); the first trajectory's
    # transitions get the same starts as above (the random candidates are drawn per transition index).
    per_traj = sae(cfg, np.stack([X[:17], X[:17]]))
    assert per_traj.shape == (2, 16)
    np.testing.assert_allclose(per_traj[0], feasible, atol=1e-6)
    assert np.median(per_traj[1]) < 0.1


def test_sae_rejects_bad_shapes(cfg):
    from dynaflow_drake.errors import UserInputError
    from dynaflow_drake.eval.sae import sae, solve_inverse_dynamics

    with pytest.raises(UserInputError, match=r"expected shape \(T, 37\) or \(N, T, 37\)"):
        sae(cfg, np.zeros((5, 36)))
    with pytest.raises(UserInputError, match="x_next: expected shape"):
        solve_inverse_dynamics(cfg, np.zeros((3, 37)), np.zeros((2, 37)))
