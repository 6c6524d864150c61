"""`data convert` on a trot recorded from another controller (an open-loop sine trot in MuJoCo C, facing +y): the
conventions checks catch a body-frame velocity, an x,y,z,w quaternion, a wrong rate and a joint order, naming the
source; per-trajectory commands and gait names convert; the source controller is recorded; `data info` judges it."""

import dataclasses

import numpy as np
import pytest

from dynaflow_drake import cli
from dynaflow_drake.data.conventions import KIND_MAJOR
from dynaflow_drake.data.convert import UNKNOWN, convert_npz, source_controller
from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S

STEPS = 60  # 1.2 s at 50 Hz


def _sine_trot(cfg, steps=STEPS, yaw=np.pi / 2):
    """States (T, 37) and actions (T, 12) of an open-loop diagonal-pair sine gait at 2.5 Hz under cfg's controller."""
    x = keyframe_state(cfg).copy()
    x[S.BASE_QUAT] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    sim, phase, amplitude = MujocoRollout(cfg), np.repeat([0.0, np.pi, np.pi, 0.0], 3), np.tile([0.0, 0.5, 0.5], 4)
    states, actions = [], []
    for k in range(steps):
        u = amplitude * np.sin(2 * np.pi * 2.5 * k * cfg.control_dt + phase)
        states.append(x), actions.append(u)
        x = sim.step(x, u)
    return np.array(states), np.array(actions)


@pytest.fixture(scope="module")
def trot(cfg):
    return _sine_trot(cfg)


def _convert(tmp_path, cfg, **arrays_and_kwargs):
    kwargs = {k: arrays_and_kwargs.pop(k) for k in list(arrays_and_kwargs) if not isinstance(arrays_and_kwargs[k], np.ndarray)}
    np.savez(tmp_path / "src.npz", **arrays_and_kwargs)
    return convert_npz(tmp_path / "src.npz", tmp_path / "out.npz", cfg, **{"gait": "trot", "command": "mean", **kwargs})


def test_a_clean_trot_converts_without_warnings(trot, cfg, tmp_path):
    states, actions = trot
    ds = _convert(tmp_path, cfg, states=states, actions=actions, controller=source_controller("project", cfg))
    assert ds.meta["convention_warnings"] == [] and ds.meta["actions_warning"] is None and ds.meta["state_changes"] == []
    np.testing.assert_allclose(load_dataset(tmp_path / "out.npz", cfg).states[0], states, atol=1e-6)


def _body_frame(states):
    out = states.copy()
    out[:, S.BASE_LINVEL] = S.body_linear_velocity(states)
    return out


def _xyzw(states):
    out = states.copy()
    out[:, S.BASE_QUAT] = states[:, [4, 5, 6, 3]]
    return out


@pytest.mark.parametrize("corrupt,fix,match", [
    (_body_frame, {"linear_velocity_frame": "body"},
     r"states\[\.\.\., 19:22\]: the base linear velocity looks body-frame .* v_world = R\(q\) v_body"),
    (_xyzw, {"quaternion_order": "xyzw"},
     r"states\[\.\.\., 3:7\]: the base quaternion looks ordered x, y, z, w .* reorder with q\[\.\.\., \[3, 0, 1, 2\]\]"),
])
def test_wrong_frame_and_quaternion_order_are_caught_and_converted_on_request(trot, cfg, tmp_path, corrupt, fix, match):
    states, _ = trot
    with pytest.raises(UserInputError, match=f"^{tmp_path / 'src.npz'}: {match}"):
        _convert(tmp_path, cfg, states=corrupt(states))
    assert not (tmp_path / "out.npz").exists()
    ds = _convert(tmp_path, cfg, states=corrupt(states), **fix)
    np.testing.assert_allclose(ds.states[0], states, atol=1e-5)
    assert len(ds.meta["state_changes"]) == 1 and ds.meta["convention_warnings"] == []


def test_wrong_rate_is_caught(trot, cfg, tmp_path):
    states, _ = trot
    with pytest.raises(UserInputError, match=r"src\.npz: states: sampled every 0\.04\d* s \(25 Hz\) judging by the base "
                                             r"position .* not every 0\.02 s \(50 Hz\): resample before converting"):
        _convert(tmp_path, cfg, states=states[::2])
    fast, _ = _sine_trot(dataclasses.replace(cfg, control_dt=0.01, substeps=1), steps=2 * STEPS)
    with pytest.raises(UserInputError, match=r"sampled every 0\.01\d* s \(100 Hz\) .*keep one step in 2, states\[:, ::2\]"):
        _convert(tmp_path, cfg, states=fast)
    assert not (tmp_path / "out.npz").exists()


def test_joint_order_by_kind_is_caught_with_the_reordering(trot, cfg, tmp_path):
    states, _ = trot
    by_kind = states.copy()
    for block in (S.JOINT_POS, S.JOINT_VEL):
        by_kind[:, block] = states[:, block][:, np.argsort(KIND_MAJOR)]
    with pytest.raises(UserInputError, match=r"src\.npz: states\[\.\.\., 7:19\]: \d+ joint\(s\) outside the "
                                             r"model's limits, e.g\. FR_calf_joint .* they fit if ordered hip x4, thigh x4, calf x4"):
        _convert(tmp_path, cfg, states=by_kind)


def test_quaternion_norm_is_normalized_or_refused(trot, cfg, tmp_path):
    states, _ = trot
    scaled = states.copy()
    scaled[:, S.BASE_QUAT] *= 1.01
    ds = _convert(tmp_path, cfg, states=scaled)
    assert "normalized them" in ds.meta["convention_warnings"][0]
    np.testing.assert_allclose(np.linalg.norm(ds.states[..., S.BASE_QUAT], axis=-1), 1.0, atol=1e-6)
    scaled[:, S.BASE_QUAT] = 0.0
    with pytest.raises(UserInputError, match=r"src\.npz: states\[\.\.\., 3:7\]: base quaternion norm 0 at trajectory 0, step 0: .*not Euler angles"):
        _convert(tmp_path, cfg, states=scaled)


def test_per_trajectory_commands_and_gait_names_convert(trot, cfg, tmp_path):
    states, _ = trot
    two = np.stack([states, states])
    ds = _convert(tmp_path, cfg, states=two, commands=np.array([[0.5, 0.0, 0.0], [1.0, 0.1, -0.2]]),
                  gait=np.array(["trot", "bound"]))
    back = load_dataset(tmp_path / "out.npz", cfg)
    assert back.commands.shape == (2, STEPS, 3) and ds.meta["commands_from"] == "file (per trajectory)"
    np.testing.assert_allclose(back.commands[1], np.broadcast_to([1.0, 0.1, -0.2], (STEPS, 3)), rtol=1e-6)
    assert back.gait[:, 0].tolist() == [0, 1] and (back.gait == back.gait[:, :1]).all()
    with pytest.raises(UserInputError, match=r"src\.npz: gait: gait: expected one of \['trot', 'bound', 'gallop'\], got 'pace'"):
        _convert(tmp_path, cfg, states=two, gait=np.array(["trot", "pace"]))
    with pytest.raises(UserInputError, match=r"src\.npz: commands: expected shape \(2, 60, 3\) per step, \(2, 3\) per "
                                             r"trajectory or \(3,\), got \(1, 2, 3\)"):
        _convert(tmp_path, cfg, states=two, commands=np.zeros((1, 2, 3)))


@pytest.mark.parametrize("name", ["states", "actions", "commands"])
def test_nan_error_names_the_source_and_writes_nothing(trot, cfg, tmp_path, name):
    states, actions = trot
    arrays = {"states": states.copy(), "actions": actions.copy(), "commands": np.zeros((STEPS, 3))}
    arrays[name][5, 2] = np.nan
    with pytest.raises(UserInputError, match=rf"^{tmp_path / 'src.npz'}: {name}: 1 non-finite value\(s\) \(NaN or inf\), "
                                             r"the first at index \[5, 2\]; drop or fill"):
        _convert(tmp_path, cfg, **arrays)
    assert not (tmp_path / "out.npz").exists()


def test_source_controller_is_recorded_never_assumed(trot, cfg, tmp_path):
    states, actions = trot
    ds = _convert(tmp_path, cfg, states=states, actions=actions)
    assert set(ds.meta["source_controller"].values()) == {UNKNOWN} and "not all this project's" in ds.meta["actions_warning"]
    (tmp_path / "ctrl.yaml").write_text("kp: 20\nkd: 0.5\naction_scale: [0.25, 0.25, 0.25]\ncontrol_dt: 0.02\n")
    recorded = source_controller(tmp_path / "ctrl.yaml", cfg)
    assert recorded == {"kp": 20.0, "kd": 0.5, "action_scale": [0.25] * 12, "nominal_pose": UNKNOWN, "control_dt": 0.02}
    (tmp_path / "bad.yaml").write_text("kp: 20\ngains: 3\n")
    with pytest.raises(UserInputError, match=r"bad\.yaml: unknown key\(s\) \['gains'\]; expected any of \['kp', 'kd'"):
        source_controller(tmp_path / "bad.yaml", cfg)


def test_cli_warns_on_stderr_and_refuses_in_one_line(trot, tmp_path, capsys):
    states, actions = trot
    np.savez(tmp_path / "src.npz", states=states, actions=actions)
    assert cli.main(["data", "convert", str(tmp_path / "src.npz"), "--out", str(tmp_path / "o.npz"), "--gait", "0",
                     "--command", "mean"]) == 0
    captured = capsys.readouterr()
    assert "wrote" in captured.out and captured.err.startswith("dynaflow: warning: ") and "--controller" in captured.err
    np.savez(tmp_path / "body.npz", states=_body_frame(states))
    assert cli.main(["data", "convert", str(tmp_path / "body.npz"), "--out", str(tmp_path / "o2.npz"), "--gait", "trot",
                     "--command", "1", "0", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"dynaflow: error: {tmp_path / 'body.npz'}: ") and "\n" not in err and not (tmp_path / "o2.npz").exists()
    assert cli.main(["data", "convert", str(tmp_path / "body.npz"), "--out", str(tmp_path / "o2.npz"), "--gait", "trot",
                     "--command", "1", "0", "0", "--linear-velocity-frame", "body"]) == 0


def test_unconverted_file_says_how_to_convert(trot, cfg, tmp_path):
    np.savez(tmp_path / "plain.npz", states=trot[0])
    with pytest.raises(UserInputError, match=r"missing array 'meta' .* convert it first: dynaflow data convert .*plain\.npz"):
        load_dataset(tmp_path / "plain.npz", cfg)


def test_verdict_of_state_only_data(trot, cfg, tmp_path):
    from dynaflow_drake.data.verdict import dataset_verdict

    states, _ = trot
    clean = dataset_verdict(_convert(tmp_path, cfg, states=states), cfg, None, None)
    assert clean["text"] == "not replayed (no actions: state-only data, which DynaFlow trains on)"
    noisy = states.copy()
    noisy[:, S.BASE_LINVEL] += np.random.default_rng(0).normal(0.0, 0.5, (STEPS, 3))  # fits no frame: a warning
    ds = _convert(tmp_path, cfg, states=noisy)
    assert "does not match the finite-differenced base position" in ds.meta["convention_warnings"][0]
    assert dataset_verdict(ds, cfg, None, None)["verdict"] == "conventions mismatch"


def test_info_verdict_tells_a_foreign_controller_from_feasible_data(cfg, tmp_path):
    """Replays under Φ (MJX): the same open-loop trot under kp 20 / kd 0.5 is a conventions mismatch once recorded."""
    from dynaflow_drake.data.info import dataset_info, format_info

    verdicts = {}
    for name, run_cfg, controller in [("own", cfg, "project"), ("foreign", dataclasses.replace(cfg, kp=20.0, kd=0.5), None)]:
        states, actions = _sine_trot(run_cfg, steps=40)
        np.savez(tmp_path / f"{name}.npz", states=states, actions=actions)
        if controller is None:
            (tmp_path / "ctrl.yaml").write_text("kp: 20\nkd: 0.5\n")
            controller = tmp_path / "ctrl.yaml"
        convert_npz(tmp_path / f"{name}.npz", tmp_path / f"{name}_c.npz", cfg, gait="trot", command="mean",
                    controller=source_controller(controller, cfg))
        info = dataset_info(load_dataset(tmp_path / f"{name}_c.npz", cfg), cfg, replay=1, horizon=16)
        verdicts[name] = info["verdict"]
        assert format_info(info, name).splitlines()[-1] == f"  verdict: {info['verdict']['text']}"
    assert verdicts["own"]["verdict"] == "feasible under Φ" and len(verdicts["own"]["worst"]) == 3
    foreign = verdicts["foreign"]
    assert foreign["verdict"] == "conventions mismatch" and "kp 20.0 (this project's 40.0)" in foreign["text"]
    assert "worst transitions: trajectory 0 step" in foreign["text"] and foreign["worst"][0]["error"] > 0.1


def test_an_array_it_does_not_use_is_refused_unless_ignored(trot, cfg, tmp_path, capsys):
    """A misspelled `command` array would be left out without a word: refused, named, converted only with --ignore-extra;
    without commands the converter asks for --command (no silent default)."""
    states, _ = trot
    np.savez(tmp_path / "src.npz", states=states, command=np.tile([0.5, 0.0, 0.0], (STEPS, 1)))
    argv = ["data", "convert", str(tmp_path / "src.npz"), "--out", str(tmp_path / "o.npz"), "--gait", "trot"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "unexpected array(s) ['command']" in err and "--ignore-extra" in err and not (tmp_path / "o.npz").exists()
    assert cli.main(argv + ["--ignore-extra"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no 'commands' array; pass --command VX VY WZ" in err and "\n" not in err and not (tmp_path / "o.npz").exists()
    assert cli.main(argv + ["--ignore-extra", "--command", "50", "0", "0"]) == 2
    assert "the Go1's command envelope" in capsys.readouterr().err
    assert cli.main(argv + ["--ignore-extra", "--command", "0.5", "0", "0"]) == 0
    assert load_dataset(tmp_path / "o.npz", cfg).meta["commands_from"] == "argument"
