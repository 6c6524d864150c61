"""The gallop scenario (scenarios/gallop_mocap.yaml), the robot's `initial_state` from a dataset (lifted above
the floor, one-line errors for a bad file or index) and the `gallop` training preset."""

from pathlib import Path

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.data.dataset import Dataset, make_meta, save_dataset
from dynaflow_drake.data.mocap_diagnostics import foot_clearance
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.robot.config import REPO_ROOT
from dynaflow_drake.composition.station import build_diagram

GALLOP = REPO_ROOT / "scenarios" / "gallop_mocap.yaml"
RUN01 = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap" / "dog_run01_joint_pos.txt"
needs_mocap = pytest.mark.skipif(not RUN01.is_file(), reason=f"dog mocap data not found at {RUN01.parent} (CC BY-NC, not in the repo)")


def _sunk_dataset(path: Path, home, cfg, depth: float = 0.03) -> Dataset:
    """Two trajectories of 5 steps: the home pose sunk `depth` into the floor, moving forward at 1 m/s."""
    states = np.tile(home, (2, 5, 1))
    states[..., 2] -= depth
    states[..., 19] = 1.0
    meta = make_meta(cfg, seed=0, source="test", expert="none", precision="none", created_at="2020-01-01T00:00:00+00:00")
    ds = Dataset(states.astype(np.float32), np.zeros((2, 5, 3), np.float32), np.full((2, 5), 2, np.int32), None, meta)
    save_dataset(path, ds)
    return ds


def _hold(dataset: Path, trajectory: int = 0, step: int = 0) -> sc.Scenario:
    return sc.load_scenario(scenario_text=(
        "{duration: 0.04, controller: !HoldPose {}, visualization: {replay_html: false}, plots: false, "
        f"robot: !MujocoGo1 {{initial_state: {{dataset: '{dataset}', trajectory: {trajectory}, step: {step}}}}}}}"))


def _plant_state(built) -> np.ndarray:
    context = built.diagram.CreateDefaultContext()
    return built.station.GetOutputPort("true_state").Eval(built.station.GetMyContextFromRoot(context))


def test_gallop_scenario_loads_and_validates():
    s = sc.load_scenario(GALLOP)
    assert isinstance(s.robot, sc.MujocoGo1) and s.robot.initial_state == sc.InitialState("runs/gallop_mocap/gallop.npz", 0, 0)
    assert s.robot.action_scale == "gallop"  # the clip's joint targets are reachable with |u| <= 1
    assert isinstance(s.controller, sc.DynaFlow) and s.controller.planner.checkpoint == "runs/gallop_mocap/dynaflow"
    assert [(c.gait, c.velocity) for c in s.commands] == [("gallop", [3.37, 0.0, 0.0])]
    assert s.duration >= 5.0  # the closed loop is held past the clip's 2.54 s
    assert build_diagram(s, structure_only=True).diagram.GetSystems()  # a picture needs neither data nor weights


def test_gallop_scenario_names_the_command_that_makes_its_inputs(tmp_path, capsys):
    from dynaflow_drake.cli import main

    assert main(["run", str(GALLOP), "--out", str(tmp_path / "run"),
                 "--set", f"robot.initial_state.dataset={tmp_path / 'missing.npz'}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "missing.npz" in err and "dynaflow mocap demo" in err and "\n" not in err
    assert not (tmp_path / "run").exists()


def test_initial_state_is_the_datasets_state_lifted(tmp_path, home, cfg):
    ds = _sunk_dataset(tmp_path / "sunk.npz", home, cfg)
    built = build_diagram(_hold(tmp_path / "sunk.npz", trajectory=1, step=3), progress=False)
    x = _plant_state(built)
    np.testing.assert_array_equal(x, built.x0)
    assert foot_clearance(cfg, x[None]).min() == pytest.approx(0.0, abs=1e-9)  # lowest foot just on the floor
    lift = x[2] - ds.states[1, 3, 2]
    assert 0.02 < lift < 0.04
    np.testing.assert_allclose(np.delete(x, 2), np.delete(ds.states[1, 3], 2), atol=1e-6)  # only the height changed
    assert x[19] == pytest.approx(1.0)


def test_initial_state_above_the_floor_is_kept(tmp_path, home, cfg):
    _sunk_dataset(tmp_path / "high.npz", home, cfg, depth=-0.1)
    x = build_diagram(_hold(tmp_path / "high.npz"), progress=False).x0
    assert x[2] == pytest.approx(home[2] + 0.1, abs=1e-6)


@pytest.mark.parametrize("where, match", [
    ({"trajectory": 2}, r"robot\.initial_state\.trajectory: expected an index in \[0, 2\)"),
    ({"step": 5}, r"robot\.initial_state\.step: expected an index in \[0, 5\)"),
    ({"step": -1}, r"robot\.initial_state\.step: expected a number >= 0, got -1"),  # its field's rule, before the dataset is read
])
def test_bad_index_is_one_line_error(tmp_path, home, cfg, where, match):
    _sunk_dataset(tmp_path / "d.npz", home, cfg)
    with pytest.raises(UserInputError, match=match):
        build_diagram(_hold(tmp_path / "d.npz", **where), progress=False)


def test_bad_file_is_one_line_error(tmp_path):
    with pytest.raises(UserInputError, match=r"robot\.initial_state\.dataset: dataset not found: .*missing\.npz"):
        build_diagram(_hold(tmp_path / "missing.npz"), progress=False)
    (tmp_path / "junk.npz").write_text("not a dataset")
    with pytest.raises(UserInputError, match="junk.npz"):
        build_diagram(_hold(tmp_path / "junk.npz"), progress=False)
    with pytest.raises(UserInputError, match=r"robot\.initial_state\.dataset: expected a dataset file"):
        sc.load_scenario(scenario_text="{robot: !MujocoGo1 {initial_state: {step: 1}}}")


@needs_mocap
def test_gallop_scenario_starts_at_the_clips_first_state(tmp_path, cfg):
    from dynaflow_drake.data.retarget import retarget_file

    ds, _ = retarget_file(RUN01, cfg, start=0, end=154, progress=False)
    save_dataset(tmp_path / "gallop.npz", ds)
    s = sc.load_scenario(GALLOP, overrides=[f"robot.initial_state.dataset={tmp_path / 'gallop.npz'}",
                                            "controller=!HoldPose {}", "visualization.replay_html=false"])
    x = _plant_state(build_diagram(s, progress=False))
    clip = ds.states[0, 0]
    assert x[19] == pytest.approx(s.commands[0].velocity[0], abs=0.5)  # mid-gallop, not standing
    assert np.mean(ds.commands[0, :, 0]) == pytest.approx(s.commands[0].velocity[0], abs=0.005)
    assert foot_clearance(cfg, x[None]).min() == pytest.approx(0.0, abs=1e-9)
    assert 0.0 <= x[2] - clip[2] < 0.05
    np.testing.assert_allclose(x[3:], clip[3:], atol=1e-6)


def test_gallop_training_preset():
    c = TrainConfig.load("gallop")
    assert c.method == "dynaflow" and c.held_out_fraction == 0.0  # one clip: nothing to hold out
    assert c.model.d_model == TrainConfig.load("small").model.d_model and c.batch_size == 64
    assert c.robot().action_scale == sc.robot_config(sc.load_scenario(GALLOP)).action_scale  # the demo's default trains for its scenario


def test_mocap_compare_command(tmp_path, home, cfg, capsys):
    import json

    from dynaflow_drake.cli import main

    _sunk_dataset(tmp_path / "before.npz", home, cfg, depth=0.03)
    _sunk_dataset(tmp_path / "after.npz", home, cfg, depth=-0.05)
    args = ["mocap", "compare", str(tmp_path / "before.npz"), str(tmp_path / "after.npz"), "--labels", "clip", "rollout"]
    assert main(args + ["--json", "--plot", str(tmp_path / "c.png")]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(s) == ["clip", "rollout"]
    assert 0.02 < s["clip"]["penetration"]["max_m"] < 0.04 and s["rollout"]["penetration"]["max_m"] == 0.0
    assert (tmp_path / "c.png").read_bytes().startswith(b"\x89PNG")
    assert main(args + ["--json", "--end", "3"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rollout"]["n_steps"] == 3
    assert main(args[:-1]) == 2
    assert "--labels: expected 2 distinct labels" in capsys.readouterr().err
    assert main(args + ["--end", "1"]) == 2
    assert "--end: expected at least 2 frames" in capsys.readouterr().err
