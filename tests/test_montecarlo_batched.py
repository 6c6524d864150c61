"""The batched (JAX/MJX) Monte Carlo backend against the Drake one: traces, outcomes, statistics, resume.

Every batched rollout here has N trials, so the MJX step and the sampler compile once for the module.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.cli import main
from dynaflow_drake.montecarlo import batched
from dynaflow_drake.montecarlo.runner import trial_scenario
from dynaflow_drake.montecarlo.runner import RESULTS
from dynaflow_drake.montecarlo.spec import HOLD_POSE, Config
from dynaflow_drake.disturbances.push import Push
from dynaflow_drake.robot.config import REPO_ROOT

N = 16
SCENARIO = REPO_ROOT / "scenarios" / "push_recovery.yaml"
CKPT = str((REPO_ROOT / "models" / "checkpoints" / "dynaflow_go1").resolve())
HOLD = (Path(__file__).parent / "data" / "hold_under_pushes.yaml").read_text()
# Pushes that topple about half of the shipped planner's trials in 2 s (push_recovery.yaml, 1 m/s trot).
SPEC = (f"seed: 1\npush: {{magnitude: [0, 150], start_time: [0.5, 1.0], duration: [0.2, 0.2]}}\n"
        f"methods: {{dynaflow: {CKPT}}}\n")


def _drake_trial(scenario, config, push, seed, planner=None):
    """States (K+1, 37), actions (K, 12) and summary of one trial run as a Drake diagram."""
    from dynaflow_drake.composition.station import build_diagram
    from dynaflow_drake.composition.runner import simulate, summarize

    built = build_diagram(trial_scenario(scenario, config, push, seed), planner=planner, progress=False)
    result = simulate(built, progress=False)
    return result.states()[1], result.logs["action"], summarize(built, result)


def _records(out):
    return {r["trial"]: r for r in map(json.loads, (out / RESULTS).read_text().splitlines())}


def test_hold_pose_pushes_match_drake_tick_by_tick():
    scenario = sc.load_scenario(scenario_text=HOLD)
    config = Config(HOLD_POSE, None, None, None)
    pushes = [Push(0.2, 0.3, float(m), float(d)) for m, d in zip(np.linspace(0, 300, N), np.arange(N) * 22.5)]
    r = batched.rollout_cell(scenario, config, pushes, list(range(N)))
    traces = {}
    for b in (0, 3, 8, 15):
        X, _, s = _drake_trial(scenario, config, pushes[b], b)
        traces[b] = X
        assert np.abs(X[:, :3] - r.states[b, : len(X), :3]).max() < 1e-4  # MJX float32 vs MuJoCo C float64
        assert (bool(r.survived[b]), r.fall_time[b]) == (s["survived"], s["fall_time"])
        assert r.base_height_min[b] == pytest.approx(s["base_height_min"], abs=1e-4)
    assert r.survived[0] and not r.survived[8:].any()
    n = min(len(traces[0]), len(traces[8]))
    assert np.abs(traces[8][n - 1, :2] - traces[0][n - 1, :2]).max() > 0.05  # the push matters at this tolerance


def test_dynaflow_actions_and_trace_match_drake_with_latency():
    from dynaflow_drake.flow.planner import load_planner

    scenario = sc.load_scenario(SCENARIO, overrides=["duration=1.5", "controller.latency_ticks=1"])
    scenario.visualization.replay_html = False
    config = Config("dynaflow", CKPT, 3, 1)
    pushes, seeds = [Push(1.0, 0.1, 0.0, 0.0)] * N, [7 * b + 1 for b in range(N)]
    r = batched.rollout_cell(scenario, config, pushes, seeds)
    assert r.survived.all() and r.states.shape[1] == 76
    assert np.abs(r.actions[0] - r.actions[1]).max() > 1e-2  # each trial has its own planner noise
    planner = load_planner(CKPT)
    for b in range(3):
        X, U, s = _drake_trial(scenario, config, pushes[b], seeds[b], planner)
        assert s["survived"] and not U[0].any() and not r.actions[b, 0].any()  # latency 1: tick 0 holds
        # Same noise, conditioning and plan indexing: what is left is MJX float32 vs MuJoCo C float64 rounding, and
        # XLA's float32 code (so its rounding) differs between CPU types. Over the first 20 ticks (0.4 s) that stays
        # at rounding level (measured on an AMD EPYC: actions 1.2e-4, base height 3e-6 m; a plan off by one tick
        # differs by ~1e-1). Later, contacts amplify it until plans differ (actions by up to ~0.8 after tick 30), so
        # the claim for the whole trace is the one the Monte Carlo needs: base height within 1 cm (measured 4.3e-3 m
        # here and on an Intel CPU), a small fraction of the >= 8 cm margin above the 0.15 m failure height, and the
        # same survival.
        assert np.abs(U[:20] - r.actions[b, :20]).max() < 1e-3
        assert np.abs(X[:21, 2] - r.states[b, :21, 2]).max() < 1e-4
        assert np.abs(X[:, 2] - r.states[b, :, 2]).max() < 0.01 and bool(r.survived[b]) == s["survived"]


def test_cli_batched_agrees_with_drake_within_sampling_error(tmp_path, capsys):
    (tmp_path / "mc.yaml").write_text(SPEC + "grid: {actions_per_plan: [2], flow_steps: [1]}\n")
    common = ["montecarlo", str(SCENARIO), "--spec", str(tmp_path / "mc.yaml"), "--trials", str(N),
              "--set", "duration=2.0", "--no-progress"]
    assert main(common + ["--backend", "batched", "--out", str(tmp_path / "batched")]) == 0
    assert "batched backend: 16 trials in" in capsys.readouterr().out
    assert main(common + ["--workers", "2", "--out", str(tmp_path / "drake")]) == 0
    out = capsys.readouterr().out
    assert "drake backend: 16 trials in" in out and "trials/min)" in out
    b, d = _records(tmp_path / "batched"), _records(tmp_path / "drake")
    assert sorted(b) == sorted(d) == list(range(N))
    assert all(b[i]["push"] == d[i]["push"] and b[i]["seed"] == d[i]["seed"] for i in range(N))
    assert {r["backend"] for r in b.values()} == {"batched"}
    kb, kd = sum(r["survived"] for r in b.values()), sum(r["survived"] for r in d.values())
    assert 0 < kd < N, "the pushes should topple some trials but not all"
    p = (kb + kd) / (2 * N)
    assert abs(kb - kd) / N <= 3 * math.sqrt(2 * p * (1 - p) / N) + 1 / N  # two-proportion bound, z = 3
    assert sum(b[i]["survived"] == d[i]["survived"] for i in range(N)) >= N - 2  # same noise: only chaos may differ
    summaries = [json.loads((tmp_path / o / "summary.json").read_text()) for o in ("batched", "drake")]
    assert summaries[0].keys() == summaries[1].keys() and summaries[0]["configs"][0]["survived"] == kb


def test_batched_resume_redoes_only_the_unfinished_cell(tmp_path, capsys):
    (tmp_path / "mc.yaml").write_text(SPEC + "grid: {actions_per_plan: [2, 4], flow_steps: [1]}\n")

    def run(out, *extra):
        return main(["montecarlo", str(SCENARIO), "--spec", str(tmp_path / "mc.yaml"), "--trials", str(N),
                     "--set", "duration=1.0", "--no-progress", "--out", str(tmp_path / out), *extra])

    assert run("full", "--backend", "batched") == 0
    full = (tmp_path / "full" / RESULTS).read_text().splitlines(keepends=True)
    assert len(full) == 2 * N
    (tmp_path / "killed").mkdir()
    (tmp_path / "killed" / "meta.json").write_text((tmp_path / "full" / "meta.json").read_text())
    (tmp_path / "killed" / RESULTS).write_text("".join(full[:N]) + full[N][:40])  # killed writing the second cell
    assert run("killed", "--backend", "batched") == 0
    resumed = (tmp_path / "killed" / RESULTS).read_text().splitlines(keepends=True)
    assert resumed[:N] == full[:N] and len(resumed) == 2 * N  # the first cell was kept, the second redone once

    def strip(lines):
        return [{k: v for k, v in json.loads(x).items() if k != "wall_s"} for x in lines]

    assert strip(resumed) == strip(full)
    capsys.readouterr()
    assert run("killed") == 2  # the Drake backend does not add to a batched run
    assert "holds results of the batched backend" in capsys.readouterr().err
