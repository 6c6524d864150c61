"""Imports point one way (docs/ARCHITECTURE.md): an AST walk over the package against the allowed directions, by
folder only (no file is exempt by its name), and no two files that import each other (directly or round a loop)."""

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
    "disturbances": {"robot", "physics", "control", "systems"},
    # scenario schema (with the hardware config dataclasses), station builder, the two executors, plots
    "composition": {"robot", "physics", "data", "flow", "control", "expert", "systems", "hardware", "disturbances"},
}
BELOW_TOP = set(ALLOWED)
# the top layer: jobs over many runs, benches, then the CLI's commands and the CLI itself
ALLOWED |= {
    "montecarlo": BELOW_TOP | {"eval"},
    "sim2sim": BELOW_TOP | {"eval"},
    "benchmark": BELOW_TOP | {"eval", "sim2sim"},
    "commands": BELOW_TOP | {"eval", "montecarlo", "sim2sim", "benchmark"},
    "cli": {"commands"},
}


def _unit(path: Path, package: Path) -> str:
    rel = path.relative_to(package)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imported_names(path: Path, package: Path) -> set[str]:
    """Dotted names under dynaflow_drake of the modules the file imports (top-level or inside functions):
    `from dynaflow_drake.a import b` is a.b where that is a module, else a."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "dynaflow_drake":
            base = node.module.split(".")[1:]
            for a in node.names:
                sub = ".".join(base + [a.name])
                out.add(sub if _module_file(sub, package) is not None or not base else ".".join(base))
        elif isinstance(node, ast.Import):
            out |= {".".join(a.name.split(".")[1:]) for a in node.names if a.name.split(".")[0] == "dynaflow_drake"}
    return {n for n in out if n}


def _module_file(name: str, package: Path) -> Path | None:
    """The file of a dotted module name under the package (None: a name that is not a module)."""
    parts = name.split(".")
    for candidate in (package.joinpath(*parts).with_suffix(".py"), package.joinpath(*parts, "__init__.py")):
        if candidate.exists():
            return candidate
    return None


def wrong_way_imports(package: Path = PACKAGE) -> list[str]:
    """'file: imports unit' for every import the layering forbids."""
    bad = []
    for path in sorted(package.rglob("*.py")):
        unit = _unit(path, package)
        if unit in UTILITIES or unit == "__init__":
            continue
        if unit not in ALLOWED:
            bad.append(f"{path.relative_to(package)}: unit {unit!r} has no place in the layering (add it to ALLOWED)")
            continue
        units = {n.split(".")[0] for n in _imported_names(path, package)}
        for other in sorted(units - {unit} - UTILITIES - ALLOWED[unit]):
            bad.append(f"{path.relative_to(package)}: imports {other}")
    return bad


def import_cycles(package: Path = PACKAGE) -> list[list[str]]:
    """Every set of files that import each other round a loop (strongly connected components of more than one file)."""
    files = sorted(package.rglob("*.py"))
    edges = {}
    for path in files:
        targets = {_module_file(n, package) for n in _imported_names(path, package)}
        edges[path] = sorted(t for t in targets if t is not None and t != path)
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(str(w.relative_to(package)))
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in files:
        if v not in index:
            visit(v)
    return sorted(out)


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


def test_no_import_cycles():
    assert import_cycles() == []


def test_imports_inside_functions_say_why():
    """An import stays inside a function only to keep a heavy or optional dependency (pydrake, JAX, matplotlib, ray,
    brax, ... at CLI startup or where a module's other users need none) out of its module's import; a trailing
    comment says which. Every other import is at the module's top."""
    assert unexplained_function_imports() == []


def test_a_planted_unexplained_import_is_caught(tmp_path):
    (tmp_path / "m.py").write_text("import sys\n\n\ndef f():\n    import ray  # ray: optional\n\n\ndef g():\n    import json\n")
    assert unexplained_function_imports(tmp_path) == ["m.py:9"]


def _planted(tmp_path) -> Path:
    pkg = tmp_path / "dynaflow_drake"
    (pkg / "robot").mkdir(parents=True)
    (pkg / "physics").mkdir()
    (pkg / "commands").mkdir()
    (pkg / "robot" / "config.py").write_text("from dynaflow_drake.errors import UserInputError\n")
    (pkg / "physics" / "model.py").write_text("def f():\n    from dynaflow_drake.robot.config import GO1\n")
    (pkg / "commands" / "physics.py").write_text("from dynaflow_drake.physics import model\n")
    return pkg


def test_a_planted_wrong_way_import_is_caught(tmp_path):
    pkg = _planted(tmp_path)
    assert wrong_way_imports(pkg) == []
    (pkg / "robot" / "state.py").write_text("def g():\n    from dynaflow_drake.physics import model\n")
    assert wrong_way_imports(pkg) == ["robot/state.py: imports physics"]


def test_a_file_named_commands_has_no_exemption(tmp_path):
    pkg = _planted(tmp_path)
    (pkg / "physics" / "commands.py").write_text("from dynaflow_drake.commands import physics\n")
    assert wrong_way_imports(pkg) == ["physics/commands.py: imports commands"]


def test_a_planted_two_file_cycle_is_caught(tmp_path):
    pkg = _planted(tmp_path)
    assert import_cycles(pkg) == []
    (pkg / "physics" / "rollout.py").write_text("def h():\n    from dynaflow_drake.physics.model import f\n")
    assert import_cycles(pkg) == []
    (pkg / "physics" / "model.py").write_text("from dynaflow_drake.physics import rollout\n")
    assert import_cycles(pkg) == [["physics/model.py", "physics/rollout.py"]]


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
