"""The committed diagram pictures (diagrams/*.dot, *.svg) match the diagrams the shipped scenarios build."""

import pytest
from pydrake.common.yaml import yaml_load_data

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.robot.config import REPO_ROOT
from dynaflow_drake.composition.station import build_diagram
from dynaflow_drake.systems.diagrams import diagram_dot

DIAGRAMS = REPO_ROOT / "diagrams"
SIM_SCENARIOS = [p for p in sorted((REPO_ROOT / "scenarios").glob("*.yaml"))  # not the hardware ones
                 if (yaml_load_data(p.read_text()).get("robot") or {}).get("_tag", "!MujocoGo1") == "!MujocoGo1"]
REGENERATE = "regenerate with: dynaflow diagram scenarios/{stem}.yaml --out diagrams/"


@pytest.mark.parametrize("path", SIM_SCENARIOS, ids=lambda p: p.stem)
def test_committed_picture_is_current(path):
    built = build_diagram(sc.load_scenario(path), structure_only=True)
    dot = diagram_dot(built.diagram)
    committed = DIAGRAMS / f"{path.stem}.dot"
    assert committed.exists(), REGENERATE.format(stem=path.stem)
    assert committed.read_text() == dot, f"diagrams/{path.stem}.dot is stale; " + REGENERATE.format(stem=path.stem)
    svg = (DIAGRAMS / f"{path.stem}.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    for system in built.diagram.GetSystems():
        assert f"name={system.get_name()}" in svg


def test_dot_is_the_same_for_every_build():
    path = REPO_ROOT / "scenarios" / "push_trial.yaml"
    first, second = (diagram_dot(build_diagram(sc.load_scenario(path), structure_only=True).diagram) for _ in range(2))
    assert first == second and "name=dynaflow_planner" in first and "name=disturbance_wrench" in first
