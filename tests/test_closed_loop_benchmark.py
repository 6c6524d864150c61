"""`dynaflow benchmark closed-loop`: metrics on hand cases, grid wiring, bad input, and a tiny run on both backends."""

import json
import math

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.benchmark import grid as G
from dynaflow_drake.benchmark import metrics as M
from dynaflow_drake.benchmark import report
from dynaflow_drake.cli import main
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.robot.config import GO1, REPO_ROOT

SMALL = REPO_ROOT / "models" / "checkpoints" / "dynaflow_go1"
DT = GO1.control_dt


def straight_line(home, ticks=150, yaw=0.5, v_body=(0.8, 0.1), wz=0.0):
    """States at constant heading `yaw` moving at body-frame velocity v_body (world positions integrated exactly)."""
    X = np.tile(home, (ticks, 1))
    X[:, 3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    v_world = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]) @ np.asarray(v_body)
    X[:, 0:2] = np.arange(ticks)[:, None] * DT * v_world
    X[:, 19:21], X[:, 24] = v_world, wz
    return X


def commands(ticks, vx=1.0, vy=0.0, wz=0.0, gait="trot"):
    return np.tile([GAITS.index(gait), vx, vy, wz], (ticks, 1))


def test_speed_errors_and_drift_on_a_known_trajectory(home):
    X, cmd = straight_line(home), commands(150)
    X[120:, 2] = 0.1  # falls at tick 120: the counted ticks are 100 .. 119 (settle 2 s)
    mask = M.counted_ticks(X, GO1, "tracking", 2.0)
    assert np.flatnonzero(mask).tolist() == list(range(100, 120))
    e = M.speed_errors(X, cmd, mask)
    assert e["vx_mean_error"] == pytest.approx(-0.2) and e["vx_rms_error"] == pytest.approx(0.2)
    assert e["vy_mean_error"] == pytest.approx(0.1) and e["vy_rms_error"] == pytest.approx(0.1)
    assert e["wz_rms_error"] == pytest.approx(0.0, abs=1e-12) and e["vx_achieved"] == pytest.approx(0.8)
    # cross-track: 0.1 m/s to the left of the commanded heading for 19 ticks (tick 100 to 119)
    assert M.cross_track_drift(X, cmd, mask, DT) == pytest.approx(0.1 * 19 * DT)
    assert M.cross_track_drift(X, commands(150, vy=0.1), mask, DT) == pytest.approx(0.0, abs=1e-12)


def test_yaw_rate_error_and_turning_reference(home):
    X = straight_line(home, wz=0.5)
    e = M.speed_errors(X, commands(150, wz=0.3), M.counted_ticks(X, GO1, "tracking", 2.0))
    assert e["wz_mean_error"] == pytest.approx(0.2) and e["wz_rms_error"] == pytest.approx(0.2)
    # A robot that keeps its heading while the command turns drifts to the right of the commanded arc.
    assert M.cross_track_drift(X, commands(150, vx=0.8, vy=0.1, wz=0.3), np.arange(150) >= 100, DT) < -0.05


def test_contact_score_follows_the_commanded_gait():
    t = np.arange(100)
    phase = (t // 5) % 2 == 0  # alternate every 5 ticks
    trot = np.stack([phase, ~phase, ~phase, phase], axis=1)  # FR+RL, FL+RR
    bound = np.stack([phase, phase, ~phase, ~phase], axis=1)  # FR+FL, RR+RL
    heights = np.where(np.concatenate([trot[:50], bound[50:]]), 0.0, 0.05)
    cmd = np.concatenate([commands(50), commands(50, gait="bound")])
    every = np.ones(100, bool)
    assert M.contact_score(heights, cmd, every) == 1.0
    assert M.contact_score(heights, commands(100), every) == pytest.approx(0.5)  # the bound half fails the trot test
    assert M.contact_score(heights, cmd, t < 10) == 1.0


def test_pool_weights_by_counted_ticks():
    def trial(n, rms, survived=True):
        return {"survived": survived, "fall_time": None, "counted_ticks": n, "vx_rms_error": rms, "vy_rms_error": 0.0, "wz_rms_error": 0.0,
                "vx_mean_error": -rms, "vy_mean_error": 0.0, "wz_mean_error": 0.0, "vx_achieved": 1.0 - rms,
                "contact_score": 1.0, "drift": -rms}

    empty = {k: None for k in trial(1, 0.0)} | {"survived": False, "fall_time": 1.5, "counted_ticks": 0}
    p = M.pool([trial(10, 0.1), trial(30, 0.3), empty])
    assert (p["survived"], p["trials"], p["counted_ticks"], p["mean_fall_time"]) == (2, 3, 40, 1.5)
    assert p["vx_rms_error"] == pytest.approx(math.sqrt((10 * 0.01 + 30 * 0.09) / 40))
    assert p["vx_mean_error"] == pytest.approx(-(10 * 0.1 + 30 * 0.3) / 40)
    assert p["drift_abs"] == pytest.approx(0.2)
    assert p["tracked"] == 2  # both survivors within 0.3 m/s


def test_standing_up_is_not_tracking():
    """A trial that survives a 2 m/s command by standing (v_x error -1.98) counts as survived, not as tracked."""
    def trial(vx_error, survived=True):
        return {"survived": survived, "fall_time": None if survived else 3.0, "counted_ticks": 100, "drift": 0.0,
                "contact_score": 0.1, "vx_achieved": 2.0 + vx_error, **{f"{a}_{k}_error": 0.0 for a in M.AXES for k in ("mean", "rms")},
                "vx_mean_error": vx_error}

    p = M.pool([trial(-1.98), trial(-0.29), trial(0.31), trial(0.0, survived=False)])
    assert (p["survived"], p["tracked"]) == (3, 1)


def test_grids_have_the_documented_cells_and_valid_trials():
    names = [c.name for c in G.cells(G.GRIDS["full"])]
    assert len(names) == 17 and "trot vx=1 wz=-0.5" in names and "corridor bound" in names
    quick = G.cells(G.GRIDS["quick"])
    assert [c.kind for c in quick] == ["tracking"] * 4 + ["switch", "push", "corridor"]
    grid, ck = G.GRIDS["quick"], str(SMALL)
    switch, push, corridor = (G.trial_scenarios(c, grid, ck, "dynaflow") for c in quick[4:])
    assert [s.random_seed for s in switch] == [0, 1, 2]
    assert [(c.start_time, c.gait) for c in switch[0].commands] == [(0.0, "trot"), (2.0, "bound"), (4.0, "trot")]
    assert push[0].failure == "push" and push[0].disturbances[0].magnitude == 40.0 and push[0].duration == 4.0
    assert push[0].controller.planner.checkpoint == ck and push[0].controller.actions_per_plan == 2
    assert isinstance(corridor[0].controller, sc.OpenLoopChain) and corridor[0].controller.num_actions == 450
    assert corridor[0].controller.planner.checkpoint == ck and corridor[0].corridor.width == 1.0
    chain = G.corridor_chain()  # what results.json records of the corridor cells' chain
    assert chain["actions_per_segment"] == corridor[0].controller.actions_per_segment == 12
    assert chain["path_keeping"]["path"] == {"type": "StraightLine"} and chain["path_keeping"]["heading_gain"] == 4.0
    faster = G.trial_scenarios(quick[5], grid, ck, "dynaflow", G.controller(3))
    assert faster[0].controller.actions_per_plan == 3 and G.controller() == G.CONTROLLER
    ensembled = G.trial_scenarios(quick[5], grid, ck, "dynaflow", G.controller(1, 4))
    assert (ensembled[0].controller.actions_per_plan, ensembled[0].controller.ensemble_plans) == (1, 4)
    assert push[0].controller.ensemble_plans == 2  # the shipped scenarios' 2-plan ensemble
    assert push[0].controller.command_feedback is None  # the benchmark's default: no command feedback
    fed = G.trial_scenarios(quick[5], grid, ck, "dynaflow", G.controller(command_feedback=True))
    assert fed[0].controller.command_feedback == sc.CommandFeedback()  # the scenarios' defaults (trot only)
    assert G.controller(command_feedback=True)["command_feedback"]["gaits"] == ["trot"]
    two_steps = G.controller(flow_steps=2)
    assert [s.controller.planner.flow_steps for s in (G.trial_scenarios(quick[5], grid, ck, "dynaflow", two_steps)[0],
                                                      G.trial_scenarios(quick[6], grid, ck, "dynaflow", two_steps)[0])] == [2, 2]


def test_bad_replanning_window_exits_2_with_one_line(tmp_path, capsys):
    args = ["benchmark", "closed-loop", "--checkpoint", f"D={SMALL}", "--grid", "quick", "--out", str(tmp_path / "o")]
    assert main(args + ["--actions-per-plan", "17"]) == 2
    err = capsys.readouterr().err
    assert "--actions-per-plan: expected 1..16 control ticks per plan, got 17" in err and err.count("\n") == 1
    assert main(args + ["--ensemble-plans", "0"]) == 2
    err = capsys.readouterr().err
    assert "--ensemble-plans: expected 1..16 plans averaged, got 0" in err and err.count("\n") == 1
    assert main(args + ["--flow-steps", "0"]) == 2
    err = capsys.readouterr().err
    assert "--flow-steps: expected >= 1 integration steps per plan, got 0" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_seeds_and_first_seed_pick_the_trials():
    grid, ck = G.with_seeds(G.GRIDS["quick"], 2, 10), str(SMALL)
    assert grid.seed_list() == [10, 11] and G.with_seeds(grid, None, None) == grid
    assert [[s.random_seed for s in G.trial_scenarios(c, grid, ck, "dynaflow")] for c in G.cells(grid)[3:]] == [[10, 11]] * 4
    assert G.with_seeds(G.GRIDS["full"], 20, None).seed_list() == list(range(20))
    assert report._seeds([10, 11]) == "2 seeds (10-11)" and report._seeds(list(range(10))) == "10 seeds"


@pytest.mark.parametrize("flag,value,expected", [("--seeds", "0", "--seeds: expected >= 1 trials per cell, got 0"),
                                                 ("--first-seed", "-1", "--first-seed: expected a seed >= 0, got -1")])
def test_bad_seeds_exit_2_with_one_line(flag, value, expected, tmp_path, capsys):
    args = ["benchmark", "closed-loop", "--checkpoint", f"D={SMALL}", "--grid", "quick", "--out", str(tmp_path / "o")]
    assert main(args + [flag, value]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("arg,expected", [
    ("DynaFlow", "expected NAME=PATH"),
    ("DynaFlow=models/checkpoints/no_such_model", "--checkpoint DynaFlow: checkpoint folder not found"),
    ("V=models/checkpoints/vanilla_go1", "'vanilla' model, which plans states but no actions"),
])
def test_bad_checkpoint_exits_2_with_one_line(arg, expected, tmp_path, capsys):
    assert main(["benchmark", "closed-loop", "--checkpoint", arg, "--grid", "quick", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_tiny_grid_writes_results_and_backends_agree(tmp_path):
    from dynaflow_drake.benchmark.run import load_checkpoints, run_benchmark

    grid = G.Grid("tiny", seeds=2, duration=1.2, gaits=("trot",), speeds=(0.5,), turns=((0.5, 0.0, 0.3),),
                  switch_times=None, push_gaits=(), corridor_gaits=(), settle_s=0.4)
    cks = load_checkpoints({"small": SMALL})
    results = {b: run_benchmark(cks, grid, b, tmp_path / b, progress=False) for b in ("batched", "drake")}
    out = tmp_path / "batched"
    saved = json.loads((out / "results.json").read_text())
    assert [r["cell"] for r in saved["cells"]] == ["trot vx=0.5", "trot vx=0.5 wz=+0.3"]
    assert len(saved["trials"]) == 4 and saved["protocol"]["seeds"] == [0, 1]
    assert saved["protocol"]["checkpoints"][0]["step"] == json.loads((SMALL / "checkpoint.json").read_text())["step"] and len(saved["protocol"]["checkpoints"][0]["sha256"]) == 64
    assert "| trot vx=0.5 wz=+0.3 | small | 2/2 | 2/2 | – | 1.64 |" in (out / "table.md").read_text()  # 2 x 41 ticks
    assert "Controller: 2 control ticks per plan (25 Hz replanning), 1 flow step(s), latency 0 ticks, each action the mean of the last 2 plans'" in (out / "table.md").read_text()
    assert (out / "speed.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for b, d in zip(results["batched"]["trials"], results["drake"]["trials"]):
        assert (b["cell"], b["seed"], b["survived"], b["counted_ticks"]) == (d["cell"], d["seed"], d["survived"], d["counted_ticks"])
        # same planner noise and timing: only MJX float32 vs MuJoCo C float64 drift separates the two
        assert b["vx_achieved"] == pytest.approx(d["vx_achieved"], abs=0.02)
    assert results["batched"]["trials"][0]["counted_ticks"] == 41  # ticks 20 .. 60 of a 1.2 s run (x_60 at the end)


class ClaimsLeftPlanner:
    """Zero actions (the robot stands), planned states from the MuJoCo rollout but with the base claimed 0.6 m left."""

    def __init__(self):
        from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

        self.cfg, self.horizon, self.flow_steps = GO1, GO1.horizon, 1
        self._rollout = MujocoRollout(GO1)

    def plan(self, x0, c, key=None):
        U = np.zeros((self.horizon, 12))
        X = self._rollout.rollout(x0, U)
        X[:, 1] = 0.6
        return X, U


def test_corridor_trials_report_the_planned_and_the_executed_check_and_their_divergence():
    from dynaflow_drake.benchmark.run import _run_drake

    grid = G.GRIDS["quick"]
    trial = G.trial_scenarios(G.cells(grid)[-1], grid, str(SMALL), "dynaflow")[0]
    _, extra = _run_drake(trial, {trial.controller.planner.key(): ClaimsLeftPlanner()})
    assert extra["survived"] and not extra["corridor_reached"] and extra["corridor_inside"] and not extra["corridor_passed"]
    assert not extra["planned_corridor_passed"] and extra["corridor_max_lateral"] < 0.05
    assert extra["divergence_max_xy"] == pytest.approx(0.6, abs=0.05) and extra["divergence_final_xy"] == pytest.approx(0.6, abs=0.05)
    cell = M.pool([{**extra, "fall_time": None, "counted_ticks": 0}, {**extra, "fall_time": None, "counted_ticks": 0,
                                                                     "divergence_max_xy": 1.0, "corridor_passed": True}])
    assert (cell["corridor_passed"], cell["corridor_reached"], cell["corridor_inside"], cell["planned_corridor_passed"]) == (1, 0, 2, 0)
    assert cell["divergence_max_xy_worst"] == 1.0 and cell["divergence_max_xy_mean"] == pytest.approx((extra["divergence_max_xy"] + 1) / 2)


def test_the_table_has_the_chains_rows():
    from dynaflow_drake.benchmark.report import table_markdown

    keys = {f"{a}_{k}_error": None for a in M.AXES for k in ("mean", "rms")}
    row = {"cell": "corridor trot", "checkpoint": "D", "kind": "corridor", "trials": 10, "survived": 9, "tracked": 6, "mean_fall_time": 3.0,
           "counted_ticks": 0, "drift_abs": None, "contact_score": None, **keys, "corridor_passed": 7, "corridor_reached": 8,
           "corridor_inside": 9, "planned_corridor_passed": 10, "corridor_max_lateral_mean": 0.1, "corridor_max_lateral_worst": 0.6,
           "divergence_max_xy_mean": 0.25, "divergence_max_xy_worst": 1.5, "divergence_final_xy_mean": 0.2,
           "divergence_final_xy_worst": 1.25}
    protocol = {"grid": "g", "seeds": list(range(10)), "backend": "batched", "control_dt": 0.02, "settle_s": 2.0,
                "controller": G.CONTROLLER, "checkpoints": [], "machine": {"cpu": "c", "jax_backend": "cpu"},
                "corridor_chain": {"actions_per_segment": 12, "path_keeping": {"path": {"type": "StraightLine"}}}}
    table = table_markdown({"protocol": protocol, "cells": [row], "wall_s": 1.0})
    assert "Open-loop chains (12 actions per segment, path keeping on a StraightLine path)" in table
    assert "| corridor trot | D | 9/10 | 8/10 | 9/10 | 7/10 | 10/10 | 0.100 / 0.600 | 0.250 / 1.500 | 0.200 / 1.250 |" in table
    assert "| corridor trot | D | 9/10 | 6/10 | 3.00 |" in table and "D: survived 9/10, tracked 6/10." in table
