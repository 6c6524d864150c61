"""The notebooks in notebooks/ run top to bottom (executed here with nbclient) and are committed without outputs."""

from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _execute(name: str, out: Path, monkeypatch) -> nbformat.NotebookNode:
    """Run one notebook in a fresh kernel from notebooks/, its files under `out`; a failing cell fails the test."""
    monkeypatch.setenv("DYNAFLOW_NOTEBOOK_OUT", str(out))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbclient.NotebookClient(nb, timeout=1200, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    return nb


def _text(nb) -> str:
    """Everything the cells printed or returned as text."""
    parts = []
    for cell in nb.cells:
        for output in cell.get("outputs", []):
            parts.append(output.get("text", ""))
            parts.append(output.get("data", {}).get("text/plain", ""))
    return "\n".join(parts)


def _has_image(nb) -> bool:
    return any("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.name)
def test_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{path.name} has no code cells"
    assert all(not c.outputs and c.execution_count is None for c in code), f"{path.name}: strip its outputs before committing"


@pytest.mark.slow
def test_quickstart(tmp_path, monkeypatch):
    nb = _execute("quickstart.ipynb", tmp_path, monkeypatch)
    text = _text(nb)
    assert "states (16, 37), actions (16, 12)" in text
    assert "'survived'" in text and "'realtime_factor'" in text  # the scenario's summary was shown
    assert _has_image(nb)  # the plan's plot
    assert any("text/html" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))  # the replay
    assert (tmp_path / "trot" / "replay.html").stat().st_size > 10_000
    assert (tmp_path / "mc" / "summary.json").is_file() and "dynaflow" in text


@pytest.mark.slow
def test_push_recovery(tmp_path, monkeypatch):
    nb = _execute("push_recovery.ipynb", tmp_path, monkeypatch)
    text = _text(nb)
    assert "push (N): [0.0, 50.0, 100.0, 150.0]" in text
    assert " dynaflow survived " in text and " sa survived " in text
    assert _has_image(nb)  # the survival curves
    records = (tmp_path / "mc" / "results.jsonl").read_text().splitlines()
    assert len(records) == 2 * 4 * 12  # methods x push values x trials
