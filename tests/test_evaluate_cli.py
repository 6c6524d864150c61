"""`dynaflow evaluate` end to end on a tiny dataset file and tiny DynaFlow, Vanilla and State-Action checkpoints."""

import json

import matplotlib.image
import numpy as np
import pytest

from dynaflow_drake import cli
from dynaflow_drake.data.dataset import Dataset, dataset_hash, save_dataset
from dynaflow_drake.commands.eval import parse_checkpoints
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.train import Trainer, run_loop
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

N, TRACK = 4, 2
# --sae-batch: the tracking batch (5 entries x TRACK plans); on a CPU the solver runs 32 rows at a time whatever it is.
SAE_BATCH = 5 * TRACK
TINY = {"model": "small", "batch_size": 8, "steps": 2, "log_every": 1, "checkpoint_every": 2, "held_out_fraction": 0.25}
ENTRIES = ["Data", "DynaFlow", "Vanilla", "SA-State", "SA-Rollout"]
PHI_TOLERANCE = 5e-3  # MJX float32 plans vs a MuJoCo C float64 replay over 16 steps (as in tests/test_flow.py)


@pytest.fixture(scope="module")
def checkpoints(random_action_dataset, arrays, tmp_path_factory):
    """One tiny checkpoint per method, trained 2 steps on the dataset's trajectories."""
    path, _ = random_action_dataset
    root = tmp_path_factory.mktemp("eval_ckpts")
    out = {}
    for name, method in (("DynaFlow", "dynaflow"), ("Vanilla", "vanilla"), ("SA", "sa")):
        trainer = Trainer.create(TrainConfig.from_dict({**TINY, "method": method}), arrays)
        run_loop(trainer, root / method, dataset_hash(path), progress=False)
        out[name] = root / method
    return out


@pytest.fixture(scope="module")
def evaluated(random_action_dataset, checkpoints, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_out")
    argv = ["evaluate", "--dataset", str(random_action_dataset[0]), "--out", str(out), "--n", str(N), "--seed", "3",
            "--tracking", str(TRACK), "--sae-batch", str(SAE_BATCH)]
    for name, path in checkpoints.items():
        argv += ["--checkpoint", f"{name}={path}"]
    rc = cli.main(argv)
    return rc, out, json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_evaluate_writes_results_for_every_entry(evaluated):
    rc, _, results = evaluated
    assert rc == 0
    assert list(results["entries"]) == ENTRIES
    H = results["protocol"]["horizon"]
    for label, e in results["entries"].items():
        assert e["sae"]["count"] == N * H, label  # every transition of every plan, x0 -> first state included
        s = e["sae"]
        assert 0 <= s["min"] <= s["q1"] <= s["median"] <= s["q3"] <= s["max"] and np.isfinite(s["mean"])
        assert set(e["sae_by_group"]) == {"base_position", "orientation", "joint_position", "base_velocity", "joint_velocity"}
        if label == "Data":
            assert "tre" not in e and "speed_bias" not in e
        else:
            assert e["tre"]["count"] == N and e["tre"]["min"] >= 0
            assert e["speed_bias"]["count"] == N and np.isfinite(e["speed_bias"]["mean"])
        assert e["tracking"]["runs"] == TRACK and 0 <= e["tracking"]["survival_mean"] <= 1


@pytest.mark.slow
def test_protocol_records_checkpoints_seeds_and_solver(evaluated, random_action_dataset, checkpoints):
    _, _, results = evaluated
    p = results["protocol"]
    assert p["dataset_hash"] == dataset_hash(random_action_dataset[0]) and p["n_samples"] == N
    assert p["window_seed"] == 3 and p["noise_seed"] == 3 and p["flow_steps"] == 1
    assert "EMA" in p["checkpoint_selection"]
    for name, path in checkpoints.items():
        c = p["checkpoints"][name]
        assert c["path"] == str(path) and c["step"] == 2 and c["param_count"] > 0 and c["complete"]
    solver = p["sae"]["solver"]
    assert solver["iterations"] >= 1 and solver["damping"] > 0 and solver["tol"] >= 0 and solver["box"] == [-1.0, 1.0]
    assert p["tracking"]["failure"] == {"min_height": 0.2, "min_up_z": 0.5}


@pytest.mark.slow
def test_feasible_entries_have_lower_sae_than_predicted_states(evaluated):
    """DynaFlow and SA-Rollout are Φ rollouts; the barely trained Vanilla and SA-State predict near-mean states."""
    e = evaluated[2]["entries"]
    feasible = max(e["DynaFlow"]["sae"]["median"], e["SA-Rollout"]["sae"]["median"])
    assert min(e["Vanilla"]["sae"]["median"], e["SA-State"]["sae"]["median"]) > 2 * feasible, {k: v["sae"]["median"] for k, v in e.items()}


@pytest.mark.slow
def test_rollout_entries_are_phi_of_their_actions_and_tre_compares_with_the_reference(cfg, evaluated):
    _, out, results = evaluated
    sim = MujocoRollout(cfg)
    with np.load(out / "metrics.npz") as z:
        x0, reference = z["x0"], z["reference"]
        for label in ("DynaFlow", "SA-Rollout"):
            replay = np.stack([sim.rollout(a, u) for a, u in zip(x0, z[f"{label}/actions"])])
            assert np.abs(replay - z[f"{label}/states"]).max() < PHI_TOLERANCE, label
        np.testing.assert_array_equal(z["SA-State/actions"], z["SA-Rollout/actions"])
        assert "Vanilla/actions" not in z.files
        for label, e in results["entries"].items():
            np.testing.assert_allclose(z[f"{label}/sae"].mean(), e["sae"]["mean"], rtol=1e-6)
            if "tre" in e:
                tre = ((z[f"{label}/states"].astype(np.float64) - reference) ** 2).mean(axis=(1, 2))
                np.testing.assert_allclose(z[f"{label}/tre"], tre, rtol=1e-5)
                np.testing.assert_allclose(tre.mean(), e["tre"]["mean"], rtol=1e-5)
        assert z["DynaFlow/states"].shape == (N, results["protocol"]["horizon"], 37)


@pytest.mark.slow
def test_box_plot_and_tracking_plot_are_pngs(evaluated):
    _, out, _ = evaluated
    for name in ("sae_tre.png", "tracking.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(out / name)
        assert img.shape[0] > 200 and img.shape[1] > 400 and img.std() > 0.01, name  # drawn, not blank


def test_bad_checkpoint_specs_are_one_line_errors(random_action_dataset, tmp_path, capsys):
    with pytest.raises(UserInputError, match="expected NAME=PATH"):
        parse_checkpoints(["just/a/path"])
    with pytest.raises(UserInputError, match="given twice"):
        parse_checkpoints(["A=x", "A=y"])
    rc = cli.main(["evaluate", "--dataset", str(random_action_dataset[0]), "--out", str(tmp_path), "--checkpoint", f"X={tmp_path / 'none'}"])
    assert rc == 2 and "not a checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_checkpoints_of_another_dataset_are_refused(random_action_dataset, checkpoints, tmp_path, capsys):
    path, ds = random_action_dataset
    other = tmp_path / "other.npz"
    save_dataset(other, Dataset(ds.states[:, ::-1].copy(), ds.commands, ds.gait, ds.actions, ds.meta))
    rc = cli.main(["evaluate", "--dataset", str(other), "--out", str(tmp_path / "o"), "--checkpoint", f"V={checkpoints['Vanilla']}"])
    err = capsys.readouterr().err
    assert rc == 2 and "--allow-dataset-mismatch" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_tracking_marks_failures_and_stops_there(cfg, home, evaluated):
    """Upside-down starts fail at the first step (NaN afterwards); upright ones holding home survive."""
    from dynaflow_drake.eval.tracking import survival_summary, track

    flipped = home.copy()
    flipped[2] = 0.4
    flipped[3:7] = [0.0, 1.0, 0.0, 0.0]  # 180 degrees about the base x-axis
    x0 = np.stack([flipped] * (SAE_BATCH // 2) + [home] * (SAE_BATCH // 2))
    plans = np.repeat(x0[:, None], 4, axis=1)
    res = track(cfg, x0, plans)  # batch 10: the solver compiled by `evaluate` is reused
    k = SAE_BATCH // 2
    assert (res["failed_at"][:k] == 0).all() and (res["failed_at"][k:] == -1).all()
    np.testing.assert_array_equal(res["survival"], [0.0] * k + [1.0] * k)
    assert np.isfinite(res["states"][:k, 0]).all() and np.isnan(res["states"][:k, 1:]).all()
    assert np.isfinite(res["states"][k:]).all()
    assert survival_summary(res)["survived"] == k
