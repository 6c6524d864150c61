"""`dynaflow run` / `dynaflow stand`: the outputs of a run, and bad input giving exit 2, one line, nothing written."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dynaflow_drake import cli
from dynaflow_drake.robot.config import REPO_ROOT
from dynaflow_drake.composition.scenario import load_scenario

SCENARIOS = REPO_ROOT / "scenarios"
CHECKPOINT = REPO_ROOT / "models" / "checkpoints" / "dynaflow_go1"  # the main job's
SUMMARY_KEYS = {"survived", "duration", "distance", "lateral_deviation", "mean_forward_speed", "commanded_forward_speed",
                "realtime_factor", "planner_latency_ms_p50", "planner_latency_ms_p95"}


def _dynaflow(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "dynaflow_drake.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO_ROOT)


def test_run_writes_summary_replay_plots_and_realized_scenario(tmp_path):
    out = tmp_path / "stand"
    res = _dynaflow("run", str(SCENARIOS / "stand.yaml"), "--out", str(out), "--set", "duration=1.0", "--no-progress")
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["survived"] is True and summary["duration"] == pytest.approx(1.0)
    assert summary["realtime_factor"] > 1 and summary["planner_latency_ms_p50"] is None
    realized = load_scenario(out / "scenario.yaml")
    assert realized.duration == 1.0 and realized == load_scenario(SCENARIOS / "stand.yaml", overrides=["duration=1.0"])
    html = (out / "replay.html").read_text()
    assert "<html" in html.lower() and "<script src=" not in html.lower()  # self-contained
    assert (out / "plots.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    log = np.load(out / "log.npz")
    assert log["true_state"].shape == (50, 37) and log["action"].shape == (50, 12)
    assert str(out / "summary.json") in res.stdout


def test_stand_command_is_the_hold_pose_scenario(tmp_path):
    assert cli.main(["stand", "--seconds", "0.5", "--out", str(tmp_path / "s"), "--no-progress"]) == 0
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["controller"] == "HoldPose" and summary["survived"] and summary["duration"] == pytest.approx(0.5)


BAD_FILES = {
    "unknown_key.yaml": ("duration: 1\nrobots: !MujocoGo1 {}\n", "robots: unknown key"),
    "wrong_type.yaml": ("duration: fast\n", "duration: expected float"),
    "python_tag.yaml": ("controller: !!python/object/apply:os.system {args: [touch pwned]}\n", "unknown tag"),
    "bad_syntax.yaml": ("commands: [{gait: trot\n", "invalid YAML"),
    "wrong_nested_type.yaml": ("controller: !DynaFlow {planner: {flow_steps: many}}\n", "controller.planner.flow_steps"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_malformed_yaml_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, name):
    text, expected = BAD_FILES[name]
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("dynaflow: error:") and expected in err and name in err, err
    assert not out.exists() and not (tmp_path / "pwned").exists()


@pytest.mark.parametrize("override, expected", [
    ("controller.planner.checkpoint=/nonexistent/ckpt", "controller.planner.checkpoint: checkpoint folder not found"),
    ("robot.model=missing_scene.xml", "robot.model: MJCF model file not found"),
    ("controller.actions_per_plan=twelve", "controller.actions_per_plan: expected int"),
])
def test_missing_files_and_bad_overrides_exit_2(tmp_path, capsys, override, expected):
    out = tmp_path / "out"
    assert cli.main(["run", str(SCENARIOS / "trot_closed_loop.yaml"), "--out", str(out), "--set", override, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err, err
    assert not out.exists()


def test_cli_error_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: 1\ncontroler: !HoldPose {}\n")
    res = _dynaflow("run", str(bad), "--out", str(tmp_path / "out"))
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [f"dynaflow: error: {bad}: controler: unknown key (expected one of: "
                                               "commands, controller, corridor, description, disturbances, duration, "
                                               "failure, inputs_made_by, plots, random_seed, robot, stop_on_failure, target_realtime_rate, "
                                               "visualization)"]
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not CHECKPOINT.exists(), reason=f"needs the shipped checkpoint {CHECKPOINT}")
def test_closed_loop_trot_with_the_shipped_checkpoint_stays_up(tmp_path):
    out = tmp_path / "trot"
    res = _dynaflow("run", str(SCENARIOS / "trot_closed_loop.yaml"), "--out", str(out), "--set", "duration=2.0",
                    "--set", "visualization.replay_html=false", "--no-progress", timeout=1200)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["survived"] is True and summary["duration"] == pytest.approx(2.0)
    assert summary["planner_status"]["plans"] == 50 and summary["planner_status"]["rejected_nonfinite"] == 0  # every 0.04 s
    assert summary["planner_latency_ms_p50"] > 0
