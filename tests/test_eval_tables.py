"""`dynaflow table`: the paper's two tables' entries, their markdown, and the method-selection options of `dynaflow evaluate`."""

from pathlib import Path

import pytest

from dynaflow_drake import cli
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.commands.eval import parse_methods
from dynaflow_drake.eval.tables import markdown, table_methods

CKPTS = {"vanilla": Path("v"), "sa": Path("s"), "dynaflow": Path("d")}


def test_the_tables_have_the_papers_rows_on_the_right_checkpoints():
    sim = table_methods("sim-rollouts", CKPTS, {"scale": 2e-5, "steps": 3})
    assert list(sim) == ["Vanilla", "Guidance", "Projection", "Tracker", "SA-State", "SA-Rollout", "DynaFlow"]
    assert [m.kind for m in sim.values()] == ["vanilla", "guidance", "projection", "tracker", "sa-state", "sa-rollout", "dynaflow"]
    assert {m.checkpoint for k, m in sim.items() if k in ("Vanilla", "Guidance", "Projection", "Tracker")} == {Path("v")}
    assert sim["Guidance"].option("scale") == 2e-5 and sim["Guidance"].option("steps") == 3
    mocap = table_methods("mocap", {k: v for k, v in CKPTS.items() if k != "sa"}, {})
    assert list(mocap) == ["Vanilla", "Guidance", "Projection", "Tracker", "DynaFlow"]


def test_markdown_rows():
    stats = {"mean": 1.5, "median": 1.25}
    results = {"protocol": {"n_samples": 4, "windows": "all"},
               "entries": {"Data": {"sae": stats}, "Vanilla": {"sae": stats, "tre": stats, "tracking": {"survived": 1, "runs": 2}}}}
    lines = markdown(results, "T").splitlines()
    assert lines[4] == "| Data | 1.5 | 1.25 | – | – | – |"
    assert lines[5] == "| Vanilla | 1.5 | 1.25 | 1.5 | 1.25 | 1/2 |"


def test_method_options_are_checked_in_one_line(tmp_path, capsys):
    with pytest.raises(UserInputError, match="given twice"):
        parse_methods([], ["A=vanilla:x", "A=tracker:x"])
    with pytest.raises(UserInputError, match="reserved"):
        parse_methods([], ["Data=vanilla:x"])
    with pytest.raises(UserInputError, match="at least one"):
        parse_methods([], [])
    rc = cli.main(["evaluate", "--dataset", str(tmp_path / "d.npz"), "--out", str(tmp_path / "o"), "--method", f"V=vanilla:{tmp_path}"])
    err = capsys.readouterr().err
    assert rc == 2 and "not a checkpoint" in err and len(err.strip().splitlines()) == 1
