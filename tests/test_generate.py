"""The generator (MJX, batched): determinism, resume, metadata, the command plans, replay error under Φ, `data info`."""

import dataclasses
import json

import numpy as np
import pytest

from dynaflow_drake import cli
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.dataset import MANIFEST, Dataset, dataset_hash, load_dataset, read_manifest, write_manifest
from dynaflow_drake.data.feasibility import one_step_errors, replay_report
from dynaflow_drake.data import generate as generation
from dynaflow_drake.data.generate import command_ranges, plan_trajectory
from dynaflow_drake.data.generation_spec import PRESETS, GenerationSpec, make_spec, resolve_expert
from dynaflow_drake.data.info import coverage
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert import get_expert
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot import state as S

# CI-sized: 4 trajectories x 0.5 s after 0.2 s of warm-up, 2 per batch (two chunks); one compile serves every test.
SPEC = GenerationSpec(trajectories=4, seconds=0.5, seed=3, batch=2, warmup_seconds=0.2, expert="scripted")
# The command_rich preset with the scripted expert, at SPEC's sizes (the same compiled rollout).
RICH = make_spec("command_rich", trajectories=4, seconds=0.5, seed=3, batch=2, warmup_seconds=0.2, expert="scripted")
DT = 0.02


def generate(out, spec, cfg, progress=False):
    """The generator with the expert spec.expert names, built as `dynaflow data generate` builds it."""
    return generation.generate(out, spec, cfg, get_expert(resolve_expert(spec.expert), cfg), progress=progress)


def old_plan_trajectory(spec, ranges, index, n_warm, n_steps, x_home):
    """plan_trajectory as it was before command periods, gait switches and standing starts (verbatim)."""
    rng = np.random.default_rng([spec.seed, index])
    gait = spec.gaits[rng.integers(len(spec.gaits))]
    lo, hi = (np.asarray(r) for r in ranges[gait])
    first, second = rng.uniform(lo, hi), rng.uniform(lo, hi)
    switch = n_warm + rng.integers(n_steps // 3, max(2 * n_steps // 3, n_steps // 3 + 1))
    change = rng.random() < spec.change_prob
    commands = np.tile(first, (n_warm + n_steps, 1))
    if change:
        commands[switch:] = second
    x0 = x_home.copy()
    x0[S.JOINT_POS] += rng.uniform(-spec.init_noise, spec.init_noise, S.NU)
    return GAITS.index(gait), commands, x0


@pytest.fixture(scope="module")
def generated(tmp_path_factory, cfg):
    out = tmp_path_factory.mktemp("gen") / "d.npz"
    generate(out, SPEC, cfg, progress=False)
    return out


@pytest.fixture(scope="module")
def ds(generated, cfg):
    return load_dataset(generated, cfg)


def test_shapes_meta_and_the_simulator_recorded(ds, cfg):
    assert ds.states.shape == (4, 25, 37) and ds.actions.shape == (4, 25, 12)
    assert ds.commands.shape == (4, 25, 3) and ds.gait.shape == (4, 25)
    assert np.isfinite(ds.states).all() and np.abs(ds.actions).max() <= 1.0
    m = ds.meta
    assert m["precision"] == "float32" and "get_physics(cfg).step" in m["simulator"]
    assert m["model_hash"] == model_hash(cfg) and m["seed"] == 3 and m["expert"] == "scripted-cpg"
    assert m["generation"] == SPEC.to_dict() and set(m["command_ranges"]) == {"trot", "bound"}
    assert (ds.gait == ds.gait[:, :1]).all() and set(ds.gait[:, 0]) <= {GAITS.index("trot"), GAITS.index("bound")}


def test_generation_is_deterministic_for_a_seed(generated, ds, cfg, tmp_path):
    again = tmp_path / "again.npz"
    generate(again, SPEC, cfg, progress=False)
    assert dataset_hash(again) == dataset_hash(generated)
    other = tmp_path / "other.npz"
    generate(other, dataclasses.replace(SPEC, seed=4), cfg, progress=False)
    assert dataset_hash(other) != dataset_hash(generated)


def test_a_killed_run_resumes_to_the_same_data(generated, cfg, tmp_path):
    out = tmp_path / "dir"
    generate(out, SPEC, cfg, progress=False)
    assert dataset_hash(out) == dataset_hash(generated)
    # Simulate a kill after the first chunk: the manifest lists one chunk and is incomplete.
    manifest = read_manifest(out)
    (out / manifest["chunks"][1]["file"]).unlink()
    write_manifest(out, {**manifest, "chunks": manifest["chunks"][:1], "complete": False})
    with pytest.raises(UserInputError, match="incomplete"):
        load_dataset(out, cfg)
    generate(out, SPEC, cfg, progress=False)
    assert dataset_hash(out) == dataset_hash(generated)
    with pytest.raises(UserInputError, match=r"holds a generation with other settings \(seed\)"):
        generate(out, dataclasses.replace(SPEC, seed=9), cfg, progress=False)


def test_out_that_is_not_a_dataset_is_refused(cfg, tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(UserInputError, match="exists and is not a dataset being generated"):
        generate(tmp_path / "busy", SPEC, cfg, progress=False)
    assert not (tmp_path / "busy" / MANIFEST).exists()


def test_command_plan_is_clipped_to_the_expert_and_changes_mid_way(cfg, home):
    expert = get_expert("scripted", cfg)
    spec = dataclasses.replace(SPEC, change_prob=1.0, trajectories=50)
    ranges = command_ranges(expert, spec)
    assert ranges["bound"][1][0] == min(spec.command_high[0], expert.command_range_by_gait["bound"][1][0])
    n_warm, n_steps = 10, 30
    for i in range(50):
        plan = plan_trajectory(spec, ranges, i, n_warm, n_steps, home, DT)
        g, c, x0 = plan.gait[0], plan.commands, plan.x0
        assert (plan.gait == g).all() and plan.start == n_warm
        lo, hi = ranges[GAITS[g]]
        assert (c >= np.asarray(lo) - 1e-9).all() and (c <= np.asarray(hi) + 1e-9).all()
        switch = np.flatnonzero((c[1:] != c[:-1]).any(axis=1))
        assert len(switch) == 1 and n_warm + n_steps // 3 <= switch[0] + 1 < n_warm + 2 * n_steps // 3
        assert np.abs(x0[7:19] - home[7:19]).max() <= spec.init_noise
        assert np.array_equal(c, plan_trajectory(spec, ranges, i, n_warm, n_steps, home, DT).commands)


@pytest.mark.parametrize("expert_name", ["scripted", "ppo"])
def test_old_defaults_give_the_old_plans(cfg, home, expert_name):
    expert = get_expert(resolve_expert(expert_name), cfg)
    for spec in (GenerationSpec(trajectories=8, expert=expert_name), dataclasses.replace(SPEC, change_prob=1.0, expert=expert_name)):
        ranges = command_ranges(expert, spec)
        n_warm, n_steps = spec.steps(cfg)
        for i in (0, 1, 7, 123):
            plan = plan_trajectory(spec, ranges, i, n_warm, n_steps, home, cfg.control_dt)
            g, c, x0 = old_plan_trajectory(spec, ranges, i, n_warm, n_steps, home)
            assert (plan.gait == g).all() and plan.start == n_warm
            assert np.array_equal(plan.commands, c) and np.array_equal(plan.x0, x0)


def test_the_shipped_ppo_expert_is_the_default(cfg):
    spec = make_spec(trajectories=1)
    assert spec.expert == "ppo" and spec.command_period is None and spec.change_prob == 0.5
    assert get_expert(resolve_expert(spec.expert), cfg).name == "ppo:expert_policy.npz"


def test_command_rich_plan_depends_only_on_seed_and_index(cfg, home):
    expert = get_expert("scripted", cfg)
    spec = make_spec("command_rich", trajectories=200, expert="scripted")
    assert spec.command_period == PRESETS["command_rich"]["command_period"] and spec.change_prob == 0.0
    ranges = command_ranges(expert, spec)
    n_warm, n_steps = spec.steps(cfg)
    (a, b), (vx_lo, vx_hi) = spec.command_period, spec.gait_switch_vx
    plans = [plan_trajectory(spec, ranges, i, n_warm, n_steps, home, cfg.control_dt) for i in range(200)]
    again = plan_trajectory(dataclasses.replace(spec, batch=7, trajectories=3), ranges, 5, n_warm, n_steps, home, cfg.control_dt)
    assert np.array_equal(again.commands, plans[5].commands) and np.array_equal(again.gait, plans[5].gait)
    assert again.start == plans[5].start and np.array_equal(again.x0, plans[5].x0)
    other = plan_trajectory(dataclasses.replace(spec, seed=1), ranges, 5, n_warm, n_steps, home, cfg.control_dt)
    assert not np.array_equal(other.commands, plans[5].commands)
    switches = 0
    for p in plans:
        change = np.flatnonzero((p.commands[1:] != p.commands[:-1]).any(axis=1)) + 1
        lengths = np.diff(np.concatenate([[0], change]))  # every segment but the last, cut by the end
        assert (lengths >= round(a / cfg.control_dt)).all() and (lengths <= round(b / cfg.control_dt)).all(), lengths
        for t in np.flatnonzero(p.gait[1:] != p.gait[:-1]) + 1:
            assert t in change and vx_lo <= p.commands[t - 1, 0] <= vx_hi and vx_lo <= p.commands[t, 0] <= vx_hi
            switches += 1
        for g in np.unique(p.gait):
            lo, hi = ranges[GAITS[g]]
            c = p.commands[p.gait == g]
            assert (c >= np.asarray(lo) - 1e-9).all() and (c <= np.asarray(hi) + 1e-9).all()
    starts = np.array([p.start for p in plans])
    assert set(starts) == {0, n_warm} and 0.15 < (starts == 0).mean() < 0.35 and switches > 50


def test_command_rich_generation_records_switches_and_standing_starts(cfg, home, tmp_path):
    out = generate(tmp_path / "rich.npz", dataclasses.replace(RICH, standing_start_prob=0.5), cfg, progress=False)
    ds = load_dataset(out, cfg)
    spec = ds.meta["generation"]
    assert spec["command_period"] == list(RICH.command_period) and spec["standing_start_prob"] == 0.5
    n_warm, n_steps = RICH.steps(cfg)
    ranges = command_ranges(get_expert("scripted", cfg), RICH)
    plans = [plan_trajectory(dataclasses.replace(RICH, standing_start_prob=0.5), ranges, i, n_warm, n_steps, home, cfg.control_dt)
             for i in range(ds.n_trajectories)]
    assert {p.start for p in plans} == {0, n_warm}
    for i, plan in enumerate(plans):
        rec = slice(plan.start, plan.start + n_steps)
        assert np.array_equal(ds.commands[i], plan.commands[rec].astype(np.float32)) and np.array_equal(ds.gait[i], plan.gait[rec])
        if plan.start == 0:  # recorded from the keyframe: the plan's start state, at rest
            assert np.array_equal(ds.states[i, 0], plan.x0.astype(np.float32)) and not ds.states[i, 0, S.BASE_LINVEL.start:].any()
    assert np.isfinite(ds.states).all()


def test_spec_errors(cfg, tmp_path):
    for spec, match in [
        (dataclasses.replace(SPEC, gaits=("gallop",)), r"--gaits: expert scripted-cpg supports \['trot', 'bound'\], got 'gallop'"),
        (dataclasses.replace(SPEC, seconds=0.51), r"--seconds: expected a positive multiple of control_dt 0.02 s, got 0.51"),
        (dataclasses.replace(SPEC, command_low=(3.0, -0.5, -1.0), command_high=(4.0, 0.5, 1.0)), r"does not overlap"),
        (dataclasses.replace(SPEC, trajectories=0), r"--trajectories: expected >= 1, got 0"),
        (dataclasses.replace(RICH, command_period=(1.5, 0.5)), r"^--command-period: expected 0 < A <= B seconds, got 1.5 0.5$"),
        (dataclasses.replace(RICH, command_period=(0.0, 1.0)), r"^--command-period: expected 0 < A <= B seconds, got 0.0 1.0$"),
        (dataclasses.replace(RICH, command_period=(-1.0, -0.5)), r"--command-period: expected 0 < A <= B"),
        (dataclasses.replace(RICH, change_prob=0.5), r"--change-prob: applies without --command-period only"),
        (dataclasses.replace(SPEC, gait_switch_prob=0.2), r"--gait-switch-prob: .* also pass --command-period A B"),
        (dataclasses.replace(RICH, gait_switch_vx=(1.0, 0.0)), r"--gait-switch-vx: expected LO <= HI"),
        (dataclasses.replace(RICH, gait_switch_vx=(1.8, 2.0)), r"--gait-switch-vx: \[1.8, 2.0\] does not overlap the v_x range of bound"),
        (dataclasses.replace(RICH, standing_start_prob=1.5), r"--standing-start-prob: expected a probability in \[0, 1\], got 1.5"),
    ]:
        with pytest.raises(UserInputError, match=match):
            generate(tmp_path / "x.npz", spec, cfg, progress=False)


def test_replay_error_is_at_float32_solver_precision(ds, cfg):
    """Replaying the actions through Φ reproduces the states to the precision of Φ in float32.

    The bound is the scale at which two compilations of Φ's float32 step (or MuJoCo C in float64) disagree
    on the same input (~1e-3 in velocities); a 0.05 change in the actions is far above it."""
    report = replay_report(ds, np.arange(ds.n_trajectories), cfg, horizon=16)
    one, c64, win = report["one_step"], report["one_step_mujoco_c_float64"], report["window"]
    assert one["mean"] < 1e-3 and one["max"] < 1e-2, one
    assert one["max_by_group"]["base_position"] < 1e-5 and one["max_by_group"]["joint_position"] < 1e-4, one
    assert one["max"] < 10 * c64["max"] + 1e-6, (one, c64)
    assert win["max"] < 2e-2 and len(win["mean_by_step"]) == 16, win
    perturbed = dataclasses.replace(ds, actions=np.clip(ds.actions + 0.05, -1, 1))
    wrong = np.linalg.norm(one_step_errors(perturbed, np.arange(ds.n_trajectories), cfg), axis=-1)
    assert wrong.mean() > 20 * one["mean"], (wrong.mean(), one["mean"])


def test_info_json_and_table(generated, capsys):
    assert cli.main(["data", "info", str(generated), "--json", "--replay", "2"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["trajectories"] == 4 and info["steps"] == 25 and info["seconds_per_trajectory"] == pytest.approx(0.5)
    assert sum(g["trajectories"] for g in info["per_gait"].values()) == 4
    assert 0.0 <= info["fall_rate"] <= 1.0 and info["feasibility"]["trajectories"] == 2
    assert set(info["commands"]) == {"v_x", "v_y", "omega_z"}
    assert 0.0 <= info["command_informative"]["fraction"] <= 1.0 and info["command_informative"]["horizon"] == 16
    assert 0.0 < info["constant_command_windows"] <= 1.0
    cov = info["coverage"]
    assert cov["gait_switch_windows"] == 0.0 and cov["starts_at_rest"] == 0.0  # SPEC: one gait each, 0.2 s warm-up
    assert all(r["with_switch"] in (0.0, None) or np.isnan(r["with_switch"]) for r in cov["gait_switch_windows_by_vx"])
    assert sum(g["steps"] for g in cov["per_gait"].values()) == pytest.approx(1.0)
    assert all(g["tilt_deg"]["p5"] <= g["tilt_deg"]["p95"] for g in cov["per_gait"].values())
    assert cli.main(["data", "info", str(generated), "--replay", "0"]) == 0
    table = capsys.readouterr().out
    assert "trajectories x 25 steps" in table and "fall rate" in table and "feasibility" not in table
    assert "(constant_command_windows): " in table
    assert "command-informative windows" in table and "hold a gait switch" in table
    assert "gait-switch windows per commanded v_x" in table and ">= 1.5" in table


def test_info_counts_gait_switch_windows_per_commanded_speed_band(home):
    """3 trajectories of 40 steps, H = 16 (24 windows each): v_x 1.8 with a switch at step 20 (windows 4..19 hold it),
    v_x -1 without a switch, v_x 0.25 with a switch at step 10 (windows 0..9)."""
    T, H = 40, 16
    gait = np.zeros((3, T), np.int32)
    gait[0, 20:], gait[2, 10:] = 1, 1
    commands = np.zeros((3, T, 3), np.float32)
    commands[:, :, 0] = np.array([1.8, -1.0, 0.25])[:, None]
    ds = Dataset(np.repeat(np.asarray(home, np.float32)[None, None], 3, 0).repeat(T, 1), commands, gait, None, {})
    cov = coverage(ds, H)
    rows = {(r["lo"], r["hi"]): r for r in cov["gait_switch_windows_by_vx"]}
    assert list(rows) == [(None, -0.5), (-0.5, 0.0), (0.0, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, None)]
    assert rows[(1.5, None)]["with_switch"] == pytest.approx(16 / 24) and rows[(1.5, None)]["windows"] == pytest.approx(1 / 3)
    assert rows[(None, -0.5)]["with_switch"] == 0.0 and rows[(0.0, 0.5)]["with_switch"] == pytest.approx(10 / 24)
    assert np.isnan(rows[(1.0, 1.5)]["with_switch"]) and rows[(1.0, 1.5)]["windows"] == 0.0
    assert cov["gait_switch_windows"] == pytest.approx(26 / 72)


def test_generate_cli_writes_and_reports(cfg, tmp_path, capsys, generated):
    out = tmp_path / "cli.npz"
    argv = ["data", "generate", "--trajectories", "4", "--seconds", "0.5", "--warmup-seconds", "0.2", "--batch", "2",
            "--seed", "3", "--expert", "scripted", "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    assert dataset_hash(out) == dataset_hash(generated)
    assert not out.with_name(out.name + ".parts").exists()
    assert cli.main(argv[:-3] + ["--out", str(tmp_path / "bad.npz"), "--vx", "3", "4"]) == 2
    assert "does not overlap" in capsys.readouterr().err
    for period in (["1.5", "0.5"], ["0", "1"]):
        assert cli.main(argv[:-3] + ["--out", str(tmp_path / "bad.npz"), "--preset", "command_rich", "--expert", "scripted",
                                     "--command-period", *period]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "--command-period: expected 0 < A <= B seconds" in err, err
    assert not (tmp_path / "bad.npz").exists()


def test_a_finished_file_is_kept_and_a_foreign_one_refused(generated, cfg, tmp_path):
    before = generated.stat().st_mtime_ns
    assert generate(generated, SPEC, cfg, progress=False) == generated
    assert generated.stat().st_mtime_ns == before
    with pytest.raises(UserInputError, match="exists and was not made by this generation"):
        generate(generated, dataclasses.replace(SPEC, seed=5), cfg, progress=False)
