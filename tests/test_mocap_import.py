"""Mocap importers, resampling to the control rate, poses -> states, and the state-only dataset they make."""

import json
from pathlib import Path

import numpy as np
import pytest

from dynaflow_drake.data import mocap as M
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.dataset import load_dataset, save_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"
RUN01 = MOCAP / "dog_run01_joint_pos.txt"
needs_mocap = pytest.mark.skipif(not RUN01.is_file(), reason=f"dog mocap data not found at {MOCAP} (CC BY-NC, not in the repo)")


def _write_markers(path, frames, columns=81, rng=None):
    rng = rng or np.random.default_rng(0)
    rows = rng.normal(size=(frames, columns))
    path.write_text("\n".join(",\t".join(f"{v:.5f}" for v in r) for r in rows) + "\n")
    return rows


def test_marker_file_with_wrong_column_count_is_rejected(tmp_path):
    good = tmp_path / "good.txt"
    _write_markers(good, 3)
    assert M.load_markers(good).positions.shape == (3, 27, 3)
    bad = tmp_path / "bad.txt"
    _write_markers(bad, 3, columns=80)
    with pytest.raises(UserInputError, match=r"bad\.txt:1: expected 81 values per row .* got 80"):
        M.load_markers(bad)
    with pytest.raises(UserInputError, match="no such marker file"):
        M.load_markers(tmp_path / "missing.txt")


def test_marker_window_is_checked(tmp_path):
    path = tmp_path / "m.txt"
    _write_markers(path, 10)
    assert M.load_markers(path, 2, 7).n_frames == 5
    with pytest.raises(UserInputError, match="start < end <= 10"):
        M.load_markers(path, 5, 11)
    with pytest.raises(UserInputError, match="start < end"):
        M.load_markers(path, 5, 5)


def test_markers_are_turned_z_up(tmp_path):
    path = tmp_path / "m.txt"
    rows = _write_markers(path, 2)
    clip = M.load_markers(path)
    y_up = np.round(rows, 5).reshape(2, 27, 3)
    np.testing.assert_allclose(clip.positions[..., 2], y_up[..., 1])  # height
    np.testing.assert_allclose(clip.positions[..., 1], -y_up[..., 2])
    np.testing.assert_allclose(clip.positions[..., 0], y_up[..., 0])
    # A proper rotation: lengths and handedness kept.
    e = M.y_up_to_z_up(np.eye(3))
    assert np.isclose(np.linalg.det(e), 1.0)


@pytest.mark.parametrize("frames", [155, 154, 61, 2])
def test_resampling_preserves_duration(frames):
    t = np.arange(frames) / 60.0
    pos = np.broadcast_to((0.3 + 2.0 * t)[:, None, None], (frames, 27, 3)).copy()
    clip = M.MarkerClip(pos, 1 / 60.0, "synthetic", 0, frames)
    out = M.resample_markers(clip, 0.02)
    assert out.frame_dt == 0.02
    assert clip.duration - 0.02 < out.duration <= clip.duration + 1e-12
    np.testing.assert_allclose(out.positions[:, 0, 0], 0.3 + 2.0 * np.arange(out.n_frames) * 0.02, atol=1e-12)


@needs_mocap
def test_dog_run01_gives_128_frames_spanning_2_54_s():
    clip = M.load_markers(RUN01)
    assert clip.n_frames == 155 and np.isclose(clip.frame_dt, 1 / 60)
    assert 0.4 < clip.positions[:, 0, 2].mean() < 0.55  # pelvis height (m), Z-up
    out = M.resample_markers(M.load_markers(RUN01, 0, 154), 0.02)
    assert out.n_frames == 128 and np.isclose(out.duration, 2.54)


def _pose_doc(frames):
    return {"LoopMode": "Wrap", "FrameDuration": 1 / 60.0, "Frames": frames}


def _yaw_quat_xyzw(yaw):
    return [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]


def test_pose_file_import_and_resampling(tmp_path, cfg):
    n = 31
    t = np.arange(n) / 60.0
    joints = np.asarray(cfg.nominal_pose)[None] + 0.1 * np.sin(t)[:, None]
    frames = [[1.5 * ti, 0.0, 0.28, *_yaw_quat_xyzw(0.8 * ti), *q] for ti, q in zip(t, joints)]
    path = tmp_path / "clip.txt"
    path.write_text(json.dumps(_pose_doc(frames)))
    clip = M.load_poses(path)
    assert clip.n_frames == n and np.isclose(clip.frame_dt, 1 / 60)
    np.testing.assert_allclose(clip.root_quat[5], [np.cos(0.4 * t[5]), 0, 0, np.sin(0.4 * t[5])])  # w first
    out = M.resample_poses(clip, 0.02)
    assert clip.duration - 0.02 < out.duration <= clip.duration
    t2 = np.arange(out.n_frames) * 0.02
    np.testing.assert_allclose(out.root_quat, np.stack([np.cos(0.4 * t2), 0 * t2, 0 * t2, np.sin(0.4 * t2)], 1), atol=1e-12)
    np.testing.assert_allclose(out.root_pos[:, 0], 1.5 * t2, atol=1e-12)


def test_pose_file_errors(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text(json.dumps(_pose_doc([[0.0] * 19, [0.0] * 18])))
    with pytest.raises(UserInputError, match=r"Frames\[1\]: expected 19 values .* got 18"):
        M.load_poses(path)
    path.write_text("not json")
    with pytest.raises(UserInputError, match="not a JSON pose file"):
        M.load_poses(path)
    path.write_text(json.dumps({"Frames": []}))
    with pytest.raises(UserInputError, match="FrameDuration"):
        M.load_poses(path)
    doc = _pose_doc([[0.0] * 6 + [1.0] + [0.0] * 12] * 2)  # root quaternion x, y, z, w = (0, 0, 0, 1)
    path.write_text(json.dumps({**doc, "FrameDurations": 0.5}))  # a misspelled key: would be ignored
    with pytest.raises(UserInputError, match=r"unexpected key\(s\) \['FrameDurations'\]; .*--ignore-extra"):
        M.load_poses(path)
    assert M.load_poses(path, ignore_extra=True).n_frames == 2


def test_pose_dataset_rejects_joints_outside_the_limits(tmp_path, cfg):
    laikago_like = [0.0, 0.67, -1.25] * 4  # fine here
    bad = [0.0, 0.67, -0.5] * 4  # calf above the Go1's upper limit
    frames = [[0, 0, 0.3, 0, 0, 0, 1, *laikago_like], [0.01, 0, 0.3, 0, 0, 0, 1, *bad]]
    path = tmp_path / "p.txt"
    path.write_text(json.dumps(_pose_doc(frames)))
    with pytest.raises(UserInputError, match=r"frame 1: FR_calf_joint = -0.500 rad is outside"):
        M.pose_dataset(path, cfg)


def _quat_mul(a, b):
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def test_poses_to_states_recovers_constant_velocities(cfg):
    dt, n = 0.02, 12
    v, omega, qd = np.array([1.0, 0.5, -0.1]), np.array([0.3, -0.2, 0.5]), np.linspace(-1, 1, 12)
    q0 = np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])
    angle = np.linalg.norm(omega) * dt
    step = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * omega / np.linalg.norm(omega)])
    quats = [q0]
    for _ in range(n - 1):
        quats.append(_quat_mul(quats[-1], step))  # body-frame rotation: q_{t+1} = q_t exp(omega dt)
    t = np.arange(n) * dt
    clip = M.PoseClip(np.array([0, 0, 0.3]) + t[:, None] * v, np.array(quats),
                      np.asarray(cfg.nominal_pose) + t[:, None] * qd, dt, "synthetic")
    x = M.poses_to_states(clip)
    assert x.shape == (n, S.STATE_DIM)
    np.testing.assert_allclose(x[:, S.BASE_LINVEL], np.broadcast_to(v, (n, 3)), atol=1e-9)
    np.testing.assert_allclose(x[:, S.BASE_ANGVEL], np.broadcast_to(omega, (n, 3)), atol=1e-9)
    np.testing.assert_allclose(x[:, S.JOINT_VEL], np.broadcast_to(qd, (n, 12)), atol=1e-9)


def test_clip_dataset_follows_the_format(tmp_path, cfg):
    n, dt = 20, cfg.control_dt
    t = np.arange(n) * dt
    yaw = 0.7
    clip = M.PoseClip(np.stack([2.0 * np.cos(yaw) * t, 2.0 * np.sin(yaw) * t, 0.3 + 0 * t], 1),
                      np.tile([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)], (n, 1)), np.tile(cfg.nominal_pose, (n, 1)), dt, "c")
    ds = M.clip_dataset(M.poses_to_states(clip), cfg, "gallop", "mocap:test:0-20", retarget={"scale": 0.825})
    assert ds.states.shape == (1, n, 37) and ds.actions is None
    np.testing.assert_allclose(ds.commands[0], np.tile([2.0, 0.0, 0.0], (n, 1)), atol=1e-5)  # heading-frame v_x
    assert (ds.gait == GAITS.index("gallop")).all()
    assert ds.meta["expert"] == "none" and ds.meta["source"] == "mocap:test:0-20"
    save_dataset(tmp_path / "d.npz", ds)
    back = load_dataset(tmp_path / "d.npz", cfg)
    np.testing.assert_array_equal(back.states, ds.states)
    assert back.meta["retarget"] == {"scale": 0.825}
