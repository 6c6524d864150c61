"""Push-recovery Monte Carlo: spec validation, seeded pushes, resume, determinism, outputs, a real planner."""

import json
from pathlib import Path

import pytest

from dynaflow_drake.cli import main
from dynaflow_drake.disturbances.base import Uniform
from dynaflow_drake.disturbances.latency import Latency
from dynaflow_drake.disturbances.payload import Payload
from dynaflow_drake.montecarlo import report
from dynaflow_drake.montecarlo.run import run_montecarlo
from dynaflow_drake.montecarlo.runner import RESULTS
from dynaflow_drake.montecarlo.spec import parse_spec
from dynaflow_drake.robot.config import REPO_ROOT

HOLD = (Path(__file__).parent / "data" / "hold_under_pushes.yaml").read_text()
STRONG = "seed: 3\npush: {magnitude: [0, 300], start_time: [0.2, 0.4], duration: [0.3, 0.3]}\n"
TINY_DYNAFLOW = {"method": "dynaflow", "model": "small", "batch_size": 8, "steps": 2, "log_every": 1, "checkpoint_every": 2}


def _files(tmp_path: Path, spec: str, scenario: str = HOLD) -> tuple[Path, Path]:
    (tmp_path / "s.yaml").write_text(scenario)
    (tmp_path / "mc.yaml").write_text(spec)
    return tmp_path / "s.yaml", tmp_path / "mc.yaml"


def _outcomes(out: Path) -> dict:
    """(method, cell, trial) or, with sweeps, (method, cell, point, trial) -> the record without its wall time."""
    recs = [json.loads(line) for line in (out / RESULTS).read_text().splitlines()]
    return {(r["method"], r["cell"], r["trial"]) if r["point"] == "-" else (r["method"], r["cell"], r["point"], r["trial"]):
            {k: v for k, v in r.items() if k != "wall_s"} for r in recs}


def _run(tmp_path, spec, out, trials, workers=1):
    scenario, mc = _files(tmp_path, spec)
    return run_montecarlo(scenario, tmp_path / out, spec_path=mc, trials=trials, workers=workers, progress=False)[0]


M = "methods: {dynaflow: models/checkpoints/dynaflow_go1}\n"
BAD_SPECS = {
    "empty actions_per_plan": (M + "grid: {actions_per_plan: []}\n", "grid.actions_per_plan: expected a non-empty list"),
    "actions_per_plan 0": (M + "grid: {actions_per_plan: [0, 5]}\n", "grid.actions_per_plan: expected integers >= 1"),
    "actions_per_plan > horizon": (M + "grid: {actions_per_plan: [17]}\n", "<= the horizon 16, got 17"),
    "empty flow_steps": (M + "grid: {flow_steps: []}\n", "grid.flow_steps: expected a non-empty list"),
    "flow_steps 0": (M + "grid: {flow_steps: [0]}\n", "grid.flow_steps[0]: expected a number in [1, 64], got 0"),
    "unknown method": ("methods: {ppo: some/ckpt}\n", "methods.ppo: unknown method"),
    "no methods": ("trials: 4\n", "methods: expected at least one"),
    "unknown key": (M + "trails: 4\n", "trails: unknown key"),
    "bad push range": (M + "push: {magnitude: [50, 0]}\n", "push.magnitude: expected [min, max]"),
    "tag outside an entry": (M + "push: !Push {magnitude: [0, 1]}\n", "push: unexpected tag !Push"),
    "unknown disturbance tag": (M + "disturbances: [!Wind {speed: 3}]\n", "disturbances[0]: unknown tag !Wind"),
    "bad entry value": (M + "disturbances: [!Payload {mass: -2}]\n", "disturbances[0].mass: expected a number or !Uniform"),
    "sweep of no field": (M + "sweeps: {p: {disturbance: !Payload {}, weight: [1]}}\n",
                          "sweeps.p.weight: not a numeric field of !Payload (expected one of ['mass'])"),
    "sweep of two fields": (M + "sweeps: {p: {disturbance: !Payload {}, mass: [1], com_offset: [0]}}\n",
                            "sweeps.p: expected a mapping {disturbance: !Entry {...}, <field>: [values]} (one swept field)"),
    "sweep value out of range": (M + "sweeps: {m: {disturbance: !MotorStrength {}, strength: [1, -0.5]}}\n",
                                 "sweeps.m.disturbance.strength: expected 1 or 12 numbers in [0, 10] or !Uniform {min, max}, got [-0.5] (with strength = -0.5)"),
    "fractional ticks": (M + "sweeps: {l: {disturbance: !Latency {}, actuation_ticks: [0, 1.5]}}\n",
                         "sweeps.l.actuation_ticks: expected integers (ticks), got [0, 1.5]"),
    "two entries of a kind": (M + "disturbances: [!Payload {mass: 1}]\nsweeps: {p: {disturbance: !Payload {}, mass: [2]}}\n",
                              "sweeps.p: with the scenario's entries, scenario: disturbances[2]: expected at most one payload entry"),
    "latency above actions_per_plan": (M + "grid: {actions_per_plan: [2, 5], latency_ticks: [0, 3]}\n",
                                       "grid.latency_ticks: expected values <= every actions_per_plan (2)"),
    "latency + actions_per_plan > horizon": (M + "grid: {actions_per_plan: [15], latency_ticks: [2]}\n",
                                             "grid.actions_per_plan: expected integers >= 1 and <= the horizon 14, got 15"),
}


@pytest.mark.parametrize("name", BAD_SPECS)
def test_bad_spec_is_one_line_and_exit_2(name, tmp_path, capsys):
    spec, expected = BAD_SPECS[name]
    (tmp_path / "mc.yaml").write_text(spec)
    rc = main(["montecarlo", str(REPO_ROOT / "scenarios" / "push_recovery.yaml"), "--spec", str(tmp_path / "mc.yaml"),
               "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("dynaflow: error: ") and str(tmp_path / "mc.yaml") in err
    assert expected in err
    assert not (tmp_path / "out").exists()


def test_bad_cli_numbers_exit_2(tmp_path, capsys):
    scenario, mc = _files(tmp_path, STRONG)
    assert main(["montecarlo", str(scenario), "--spec", str(mc), "--workers", "0"]) == 2
    assert "--workers: expected an integer >= 1" in capsys.readouterr().err


def test_repo_spec_loads_and_matches_the_issue():
    from dynaflow_drake.composition import scenario as sc

    spec_path = REPO_ROOT / "scenarios" / "montecarlo" / "push_recovery.yaml"
    import yaml
    spec = parse_spec(yaml.safe_load(spec_path.read_text()), str(spec_path))
    assert spec.trials == 1000 and spec.push["magnitude"] == [0.0, 50.0] and spec.push["direction_deg"] == [0.0, 360.0]
    assert spec.push["start_time"] == [1.0, 2.0] and set(spec.methods) == {"dynaflow", "sa"}
    s = sc.load_scenario(REPO_ROOT / "scenarios" / "push_recovery.yaml")
    assert s.duration == 4.0 and s.failure == "push" and s.controller.actions_per_plan == 1  # 50 Hz at 0.02 s ticks
    assert s.commands[0].velocity == [1.0, 0.0, 0.0] and not s.disturbances


def test_sweeps_grid_and_fingerprint():
    from pydrake.common.yaml import yaml_load_data


    old = parse_spec({"seed": 1, "methods": {"dynaflow": "x"}}, "old")
    assert old.fingerprint() == {"seed": 1, "push": old.push} and [p.label for p in old.points()] == ["-"]
    spec = parse_spec(yaml_load_data("""
methods: {dynaflow: x, sa: y}
grid: {actions_per_plan: [5], latency_ticks: [0, 1]}
disturbances: [!SensorNoise {gyro_std: !Uniform {min: 0.0, max: 0.1}}]
sweeps:
  payload: {disturbance: !Payload {mass: !Uniform {min: 0, max: 1}, com_offset: [!Uniform {min: -0.02, max: 0.02}, 0, 0]},
            mass: [0, 2.5]}
  link: {disturbance: !Latency {drop_probability: 0.1}, actuation_ticks: [0, 2]}
""", private=True), "s")
    assert [c.cell for c in spec.configs(False)] == ["apc=5,fs=1,lat=0", "apc=5,fs=1,lat=1"] * 2
    points = spec.points()
    assert [p.label for p in points] == ["payload=0", "payload=2.5", "link=0", "link=2"]
    assert points[1].entry == Payload(mass=2.5, com_offset=[Uniform(-0.02, 0.02), 0.0, 0.0])
    assert points[3].entry == Latency(actuation_ticks=2, drop_probability=0.1)
    assert set(spec.fingerprint()) == {"seed", "push", "disturbances", "sweeps"}


def test_ray_not_installed_is_one_line(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    scenario, mc = _files(tmp_path, STRONG)
    assert main(["montecarlo", str(scenario), "--spec", str(mc), "--backend", "ray", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "dynaflow: error: --backend ray: the `ray` package is not installed (pip install 'dynaflow_drake[ray]')"
    assert not (tmp_path / "o").exists()


def test_sweep_curves_hold_pose(tmp_path, capsys):
    spec = STRONG + ("sweeps:\n  strength: {disturbance: !MotorStrength {torque_limit: !Uniform {min: 0.8, max: 1.0}}, "
                     "strength: [1.0, 0.3]}\n")
    scenario, mc = _files(tmp_path, spec)
    assert main(["montecarlo", str(scenario), "--spec", str(mc), "--trials", "5", "--workers", "2", "--out",
                 str(tmp_path / "out"), "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert "point" in table and "strength=0.3" in table and "curves.png" in table
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    (series,) = summary["curves"]["strength"]["series"]
    assert summary["curves"]["strength"]["values"] == [1.0, 0.3] and series["trials"] == [5, 5]
    assert series["survived"][1] < series["survived"][0], "30 % motors should hold fewer pushes"
    recs = _outcomes(tmp_path / "out")
    for i in range(5):  # both points see trial i's push and seed
        a, b = recs[("hold_pose", "-", "strength=1", i)], recs[("hold_pose", "-", "strength=0.3", i)]
        assert a["push"] == b["push"] and a["seed"] == b["seed"] and (a["sweep"], b["value"]) == ("strength", 0.3)
    assert (tmp_path / "out" / "curves.png").read_bytes().startswith(b"\x89PNG")


def test_repo_robustness_study_spec_loads():
    from dynaflow_drake.montecarlo.spec import load_spec

    spec = load_spec(REPO_ROOT / "scenarios" / "montecarlo" / "robustness.yaml")
    assert [s.name for s in spec.sweeps] == ["push", "sensor_noise", "latency", "motor_strength", "payload", "joint_friction"]
    assert set(spec.methods) == {"dynaflow", "sa"} and spec.push["magnitude"] == [0.0, 0.0]
    assert len(spec.points()) == 25 and spec.points()[0].label == "push=0"


def test_push_depends_only_on_seed_and_index():
    a = parse_spec({"seed": 7, "methods": {"dynaflow": "x"}, "grid": {"actions_per_plan": [1, 2]}}, "a")
    b = parse_spec({"seed": 7, "methods": {"sa": "y"}, "grid": {"flow_steps": [3]}, "trials": 5}, "b")
    c = parse_spec({"seed": 8, "methods": {"sa": "y"}}, "c")
    assert [a.draw_push(i) for i in range(5)] == [b.draw_push(i) for i in range(5)]
    assert a.trial_seed(4) == b.trial_seed(4) != a.trial_seed(3)
    assert a.draw_push(0) != c.draw_push(0)
    p = a.draw_push(0)
    assert 0 <= p.magnitude <= 50 and 0 <= p.direction_deg < 360 and 1 <= p.start_time <= 2


def test_wilson_interval_known_values():
    assert report.wilson(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-5)
    assert report.wilson(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    assert report.wilson(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-5)
    for n in (10, 100, 256, 1000):  # the interval holds p exactly at the edges (the figure's error bars are >= 0)
        assert report.wilson(n, n)[1] == 1.0 and report.wilson(0, n)[0] == 0.0


def test_zero_force_survives_every_trial(tmp_path):
    summary = _run(tmp_path, "seed: 0\npush: {magnitude: [0, 0], start_time: [0.2, 0.4]}\n", "zero", 4, workers=2)
    (row,) = summary["configs"]
    assert row["trials"] == 4 and row["survived"] == 4 and row["survival_rate"] == 1.0
    assert all(r["push"]["magnitude"] == 0.0 for r in _outcomes(tmp_path / "zero").values())


def test_strong_pushes_topple_some_and_rerun_is_identical(tmp_path):
    first = _run(tmp_path, STRONG, "a", 5, workers=2)
    again = _run(tmp_path, STRONG, "b", 5, workers=1)
    assert _outcomes(tmp_path / "a") == _outcomes(tmp_path / "b") and first == {**again, "scenario": first["scenario"]}
    outcomes = [r["survived"] for r in _outcomes(tmp_path / "a").values()]
    assert 0 < sum(outcomes) < 5, "the test pushes should topple some trials but not all"
    other = _run(tmp_path, STRONG.replace("seed: 3", "seed: 4"), "c", 5)
    assert [r["push"] for r in _outcomes(tmp_path / "c").values()] != [r["push"] for r in _outcomes(tmp_path / "a").values()]
    png = (tmp_path / "a" / "survival.png").read_bytes()
    assert png.startswith(b"\x89PNG") and other["configs"][0]["trials"] == 5


def test_resume_after_kill_and_truncated_line_matches_uninterrupted(tmp_path):
    full = _run(tmp_path, STRONG, "full", 5)
    _run(tmp_path, STRONG, "resumed", 2)  # "killed" after 2 trials ...
    path = tmp_path / "resumed" / RESULTS
    lines = path.read_text().splitlines(keepends=True)
    assert len(lines) == 2
    path.write_text(lines[0] + lines[1][: len(lines[1]) // 2])  # ... mid-write of the second record
    resumed = _run(tmp_path, STRONG, "resumed", 5)
    assert resumed == full | {"scenario": resumed["scenario"]}
    assert len(path.read_text().splitlines()) == 5  # trial 0 was not repeated; the cut record was rerun
    assert _outcomes(tmp_path / "resumed") == _outcomes(tmp_path / "full")
    assert json.loads((tmp_path / "resumed" / "summary.json").read_text()) == resumed


def test_resume_refuses_a_different_seed_and_a_corrupt_middle_line(tmp_path, capsys):
    _run(tmp_path, STRONG, "out", 2)
    scenario, mc = _files(tmp_path, STRONG.replace("seed: 3", "seed: 9"))
    assert main(["montecarlo", str(scenario), "--spec", str(mc), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert "holds results of a different run (differs in ['seed'])" in capsys.readouterr().err
    path = tmp_path / "out" / RESULTS
    path.write_text("{broken\n" + path.read_text())
    _files(tmp_path, STRONG)
    assert main(["montecarlo", str(scenario), "--spec", str(mc), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert f"{path}: line 1 is not a JSON record" in capsys.readouterr().err


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory, arrays):
    from dynaflow_drake.flow.config import TrainConfig
    from dynaflow_drake.flow.train import Trainer, run_loop

    out = tmp_path_factory.mktemp("mc_ckpt") / "dynaflow"
    run_loop(Trainer.create(TrainConfig.from_dict(TINY_DYNAFLOW), arrays), out, "synthetic", progress=False)
    return out


def test_real_planner_grid_same_pushes_per_cell(tmp_path, tiny_checkpoint, capsys):
    """Also: --method replaces the spec's methods (whose checkpoint does not exist)."""
    spec = ("trials: 2\nseed: 5\npush: {start_time: [0.2, 0.4]}\ngrid: {actions_per_plan: [2, 4], flow_steps: [1]}\n"
            "methods: {sa: no/such/checkpoint}\n")
    (tmp_path / "mc.yaml").write_text(spec)
    rc = main(["montecarlo", str(REPO_ROOT / "scenarios" / "push_recovery.yaml"), "--spec", str(tmp_path / "mc.yaml"),
               "--method", f"dynaflow={tiny_checkpoint}", "--out", str(tmp_path / "out"), "--set", "duration=0.6",
               "--no-progress"])
    assert rc == 0
    table = capsys.readouterr().out
    assert "apc=2,fs=1" in table and "apc=4,fs=1" in table
    recs = _outcomes(tmp_path / "out")
    assert sorted(recs) == [("dynaflow", c, i) for c in ("apc=2,fs=1", "apc=4,fs=1") for i in range(2)]
    for i in range(2):
        assert recs[("dynaflow", "apc=2,fs=1", i)]["push"] == recs[("dynaflow", "apc=4,fs=1", i)]["push"]
        assert recs[("dynaflow", "apc=2,fs=1", i)]["seed"] == recs[("dynaflow", "apc=4,fs=1", i)]["seed"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [r["trials"] for r in summary["configs"]] == [2, 2]
    assert all(r["checkpoint"] == str(tiny_checkpoint.resolve()) for r in summary["configs"])
    assert (tmp_path / "out" / "survival.png").read_bytes().startswith(b"\x89PNG")


def test_method_key_must_match_the_checkpoint(tmp_path, tiny_checkpoint, capsys):
    (tmp_path / "mc.yaml").write_text(f"methods: {{sa: {tiny_checkpoint}}}\n")
    rc = main(["montecarlo", str(REPO_ROOT / "scenarios" / "push_recovery.yaml"), "--spec", str(tmp_path / "mc.yaml"),
               "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "methods.sa:" in err and "was trained as 'dynaflow', expected 'sa'" in err
    (tmp_path / "mc.yaml").write_text(f"methods: {{dynaflow: {tmp_path}}}\n")
    assert main(["montecarlo", str(REPO_ROOT / "scenarios" / "push_recovery.yaml"), "--spec", str(tmp_path / "mc.yaml"),
                 "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert "not a checkpoint (no checkpoint.json)" in capsys.readouterr().err


@pytest.mark.parametrize("flag, expected", [
    ("sa={ck}", "--method sa: "), ("ppo={ck}", "--method ppo=...: unknown method 'ppo'"),
    ("dynaflow", "--method: expected NAME=PATH, got 'dynaflow'"),
])
def test_bad_method_flag_is_one_line(flag, expected, tmp_path, tiny_checkpoint, capsys):
    (tmp_path / "mc.yaml").write_text("methods: {dynaflow: no/such/checkpoint}\n")
    rc = main(["montecarlo", str(REPO_ROOT / "scenarios" / "push_recovery.yaml"), "--spec", str(tmp_path / "mc.yaml"),
               "--method", flag.format(ck=tiny_checkpoint), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and expected in err
    assert flag != "sa={ck}" or "was trained as 'dynaflow', expected 'sa'" in err
    assert not (tmp_path / "out").exists()


def test_ray_task_finds_or_unpacks_the_shipped_checkpoint(tmp_path, monkeypatch):
    from dynaflow_drake.montecarlo import ray_backend
    from dynaflow_drake.montecarlo.runner import folder_digest

    ckpt = REPO_ROOT / "models" / "checkpoints" / "sa_go1"
    files = {p.name: p.read_bytes() for p in ckpt.iterdir() if p.is_file()}
    fetched = []

    class Store:  # stands in for ray: the object store holds the driver's files
        @staticmethod
        def get(ref):
            fetched.append(ref)
            return files

    monkeypatch.setattr(ray_backend, "CACHE", tmp_path / "cache")
    monkeypatch.setitem(ray_backend._WORKER, "checkpoints", {})
    digest = folder_digest(ckpt)
    assert ray_backend._local_checkpoint(Store, str(ckpt), digest, ["ref"]) == str(ckpt) and not fetched  # same node
    elsewhere = str(tmp_path / "driver_only" / "sa_go1")  # a path this node does not have
    local = ray_backend._local_checkpoint(Store, elsewhere, digest, ["ref"])
    assert fetched == ["ref"] and local == str(tmp_path / "cache" / digest)
    assert {p.name: p.read_bytes() for p in Path(local).iterdir() if p.name != ".complete"} == files
    assert ray_backend._local_checkpoint(Store, elsewhere, digest, ["ref"]) == local and fetched == ["ref"]  # cached


def test_a_push_after_the_scenario_ends_is_refused(tmp_path, capsys):
    spec, _ = _files(tmp_path, "push: {start_time: [1.5, 2.0]}\n")
    rc = main(["montecarlo", str(spec), "--spec", str(tmp_path / "mc.yaml"), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "push.start_time: expected a range within the scenario (duration 1 s)" in err
    assert not (tmp_path / "out").exists()
