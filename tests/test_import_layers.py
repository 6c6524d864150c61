"""Imports point one way (docs/ARCHITECTURE.md): an AST walk over the package against the allowed directions."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dynaflow_drake"
UTILITIES = {"errors", "io", "machine", "jax_setup", "batching", "yaml_input", "config_schema"}  # importable from anywhere
# each unit (a subpackage, or a top-level module) and the units it may import besides the utilities
ALLOWED = {
    "robot": set(),
    "physics": {"robot"},
    "data": {"robot", "physics"},
    "expert": {"robot", "physics", "data"},
    "flow": {"robot", "physics", "data"},
    "control": {"robot"},
    "baselines": {"robot", "physics", "data", "flow"},
    "eval": {"robot", "physics", "data", "flow", "baselines"},
    "hardware": {"robot", "physics"},
    "systems": {"robot", "physics", "data", "flow", "control", "expert"},
    # scenario schema (with the hardware config dataclasses), station builder, runner, plots, `dynaflow run`
    "composition": {"robot", "physics", "data", "flow", "control", "expert", "systems", "hardware"},
}
ABOVE_ALL = {"montecarlo", "benchmark", "sim2sim", "cli"}  # may import every unit below them
# CLI registration modules and benchmarks run a whole job: they belong to the top (cli) layer wherever they live
TOP_LAYER_FILES = {"commands.py", "mocap_commands.py", "bench.py", "load_test.py", "fault_matrix.py"}


def _unit(path: Path, package: Path) -> str:
    rel = path.relative_to(package)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imported_units(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "dynaflow_drake":
            names = [node.module] if node.module != "dynaflow_drake" else [f"dynaflow_drake.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.split(".")[0] == "dynaflow_drake"]
        out |= {n.split(".")[1] for n in names if "." in n}
    return out


def wrong_way_imports(package: Path = PACKAGE) -> list[str]:
    """'file: imports unit' for every import the layering forbids."""
    bad = []
    for path in sorted(package.rglob("*.py")):
        unit = _unit(path, package)
        if unit in ABOVE_ALL or unit in UTILITIES or path.name in TOP_LAYER_FILES or unit == "__init__":
            continue
        if unit not in ALLOWED:
            bad.append(f"{path.relative_to(package)}: unit {unit!r} has no place in the layering (add it to ALLOWED)")
            continue
        for other in sorted(_imported_units(path) - {unit} - UTILITIES - ALLOWED[unit]):
            bad.append(f"{path.relative_to(package)}: imports {other}")
    return bad


def unexplained_function_imports(package: Path = PACKAGE) -> list[str]:
    """'file:line' of every import inside a function whose line carries no comment saying why it is not at the top."""
    out = set()
    for path in sorted(package.rglob("*.py")):
        text = path.read_text()
        lines = text.splitlines()
        for fn in ast.walk(ast.parse(text)):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out |= {f"{path.relative_to(package)}:{node.lineno}" for node in ast.walk(fn)
                        if isinstance(node, (ast.Import, ast.ImportFrom)) and "#" not in lines[node.lineno - 1]}
    return sorted(out)


def test_no_wrong_way_imports():
    assert wrong_way_imports() == []


def test_imports_inside_functions_say_why():
    """An import stays inside a function only to keep a heavy or optional dependency (pydrake, JAX, matplotlib, ray,
    brax, ... at CLI startup or where a module's other users need none) or an import cycle out of its module's
    import; a trailing comment says which. Every other import is at the module's top."""
    assert unexplained_function_imports() == []


def test_a_planted_unexplained_import_is_caught(tmp_path):
    (tmp_path / "m.py").write_text("import sys\n\n\ndef f():\n    import ray  # ray: optional\n\n\ndef g():\n    import json\n")
    assert unexplained_function_imports(tmp_path) == ["m.py:9"]


def test_a_planted_wrong_way_import_is_caught(tmp_path):
    pkg = tmp_path / "dynaflow_drake"
    (pkg / "robot").mkdir(parents=True)
    (pkg / "physics").mkdir()
    (pkg / "robot" / "config.py").write_text("from dynaflow_drake.errors import UserInputError\n")
    (pkg / "physics" / "model.py").write_text("def f():\n    from dynaflow_drake.robot.config import GO1\n")
    assert wrong_way_imports(pkg) == []
    (pkg / "robot" / "state.py").write_text("def g():\n    from dynaflow_drake.physics import model\n")
    assert wrong_way_imports(pkg) == ["robot/state.py: imports physics"]


@pytest.mark.parametrize("unit", sorted(ALLOWED))
def test_allowed_directions_have_no_cycles(unit):
    """No unit may reach itself through the allowed directions (the layering is a DAG)."""
    seen, stack = set(), list(ALLOWED[unit])
    while stack:
        u = stack.pop()
        assert u != unit, f"{unit} can import itself through {sorted(seen)}"
        if u not in seen:
            seen.add(u)
            stack.extend(ALLOWED.get(u, ()))
