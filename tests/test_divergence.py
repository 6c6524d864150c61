"""Divergence is a failure: a step MuJoCo warns about makes the state NaN (not MuJoCo's silent reset to qpos0), the
run ends as failed with its reason, nothing written holds a NaN, and MuJoCo's log goes to the run's folder."""

import json

import numpy as np

from dynaflow_drake import cli
from dynaflow_drake.data.dataset import Dataset, make_meta, save_dataset
from dynaflow_drake.physics import instability
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot.config import REPO_ROOT


def _wild(home) -> np.ndarray:
    x = np.array(home, dtype=float)
    x[25:] = 1e12  # joint velocities no motor has: MuJoCo's QVEL check trips on the first step
    return x


def test_a_step_mujoco_warns_about_is_nan_and_nothing_is_printed_or_logged_in_cwd(cfg, home, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    roll = MujocoRollout(cfg)
    instability.take_messages()
    assert np.isfinite(roll.step(home, np.zeros(12))).all() and instability.take_messages() == []
    assert np.isnan(roll.step(_wild(home), np.zeros(12))).all()  # MuJoCo itself would reset to qpos0 and go on
    assert np.isnan(roll.rollout(_wild(home), np.zeros((3, 12)))).all()  # and it stays NaN, as MJX's does
    messages = instability.take_messages()
    assert messages and "QVEL" in messages[0] and "unstable" in messages[0]
    assert list(tmp_path.iterdir()) == [] and "WARNING" not in capfd.readouterr().out


def test_a_diverging_run_fails_with_its_reason_and_writes_only_finite_values(cfg, home, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    meta = make_meta(cfg, seed=0, source="test", expert="none", precision="float32", created_at="2026-01-01T00:00:00Z")
    save_dataset(tmp_path / "wild.npz", Dataset(np.tile(_wild(home), (1, 2, 1)).astype(np.float32), np.zeros((1, 2, 3), np.float32),
                                               np.zeros((1, 2), np.int32), None, meta))
    text = ("{robot: !MujocoGo1 {initial_state: {dataset: wild.npz}}, duration: 0.5, plots: false, "
            "visualization: {replay_html: false}}")
    out = tmp_path / "out"
    assert cli.main(["run", str(REPO_ROOT / "scenarios" / "stand.yaml"), "--scenario-text", text, "--out", str(out),
                     "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())  # json.loads reads NaN too: refused below
    assert summary["survived"] is False and summary["failure"] == "physics diverged at t = 0.000 s"
    assert summary["stopped_early"] and summary["duration"] < 0.5
    json.dumps(summary, allow_nan=False)
    with np.load(out / "log.npz") as log:
        assert all(np.isfinite(log[k]).all() for k in log.files if log[k].dtype.kind == "f")
    assert "QVEL" in (out / "mujoco_log.txt").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "wild.npz"]  # no MUJOCO_LOG.TXT here


def test_the_batched_engine_judges_a_nan_state_as_divergence(home):
    from dynaflow_drake.control.judge import trials as judge  # the batched executor's judge

    X = np.tile(np.asarray(home, np.float32), (3, 6, 1))
    X[:, :, 0] = np.arange(6) * 0.01  # walking forward 1 cm per tick
    X[1, 3:, 2] = 0.1  # trial 1 falls at tick 3
    X[2, 4:] = np.nan  # trial 2's physics diverges in the step from tick 3
    survived, fall, hmin, distance, failure = judge(X, np.full(3, 5), np.full(3, 0.1), 0.02, 0.15, 0.5)
    assert survived.tolist() == [True, False, False] and fall[1:] == [0.06, 0.06]
    assert failure == [None, "fell at t = 0.060 s", "physics diverged at t = 0.060 s"]
    # distance: along the start heading up to the last finite state (control.judge.start_frame; the keyframe's yaw is 6e-4)
    assert np.isfinite(hmin).all() and np.isfinite(distance).all() and abs(distance[2] - 0.03) < 1e-7
