"""benchmarks/plan_foresight.py: the share of a fallen run's candidate plans whose own Φ rollout falls."""

import importlib.util
import json
import shutil

import numpy as np
import pytest

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import REPO_ROOT

spec = importlib.util.spec_from_file_location("plan_foresight", REPO_ROOT / "benchmarks" / "plan_foresight.py")
plan_foresight = importlib.util.module_from_spec(spec)
spec.loader.exec_module(plan_foresight)


def _run(tmp_path, states, survived=False):
    """A run folder as `dynaflow run` writes it, with these logged states (one per control tick)."""
    shutil.copy(REPO_ROOT / "scenarios" / "bound_closed_loop.yaml", tmp_path / "scenario.yaml")
    n = len(states)
    command = np.tile([1.0, 1.5, 0.0, 0.0], (n, 1))  # bound at 1.5 m/s
    np.savez(tmp_path / "log.npz", time=0.02 * np.arange(n), state_estimated=states, true_state=states, command=command)
    (tmp_path / "summary.json").write_text(json.dumps({"survived": survived, "fall_time": None if survived else 0.02 * n}))
    return tmp_path


def test_plans_from_an_upturned_base_fall_and_from_standing_do_not(tmp_path, home):
    upturned = home.copy()
    upturned[3:7] = [0.0, 1.0, 0.0, 0.0]  # 180 degrees about x: up-z = -1
    upturned[2] = 0.35
    rows = plan_foresight.foresight(_run(tmp_path, np.stack([home, upturned])), candidates=2, every=1, from_time=0.0)
    assert [r["falling_share"] for r in rows] == [0.0, 1.0]
    assert [r["to_fall_s"] for r in rows] == pytest.approx([0.04, 0.02])


def test_a_run_that_survived_is_refused(tmp_path, home):
    with pytest.raises(UserInputError, match="summary.json: expected a run that fell, got survived"):
        plan_foresight.foresight(_run(tmp_path, home[None], survived=True), candidates=2, every=1, from_time=0.0)
