"""The recipe ablation's table from closed-loop benchmark outputs (results.json), one row per run.

    .venv/bin/python benchmarks/recipe_ablation/table.py ROW=DIR [ROW=DIR ...]

Each DIR holds one sub-folder per controller setting, named `apc1`, `apc3`, `apc5`, `apc1_ens4`, ... (each a
`dynaflow benchmark closed-loop --grid full --out DIR/apcN[_ensM]` output with one checkpoint); columns missing
from a DIR print as '–'. Columns: survived / 170 per setting, then from the first setting present of
apc1_ens4, apc5: bound 1.5 and 2 m/s survived, push trot / bound survived, trot 2 m/s mean v_x error.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SETTINGS = ("apc1", "apc3", "apc5", "apc1_ens4", "apc2_ens2")
DETAIL_FROM = ("apc1_ens4", "apc5")


def _cells(folder: Path) -> dict | None:
    path = folder / "results.json"
    if not path.exists():
        return None
    rows = json.loads(path.read_text())["cells"]
    return {r["cell"]: r for r in rows}


def row(label: str, folder: Path) -> str:
    """One markdown row for the run in `folder`."""
    cells = {s: _cells(folder / s) for s in SETTINGS}
    survived = [("–" if c is None else f"{sum(r['survived'] for r in c.values())}/{sum(r['trials'] for r in c.values())}")
                for c in cells.values()]
    detail = next((cells[s] for s in DETAIL_FROM if cells[s] is not None), None)
    if detail is None:
        return f"| {label} | " + " | ".join(survived) + " | – | – | – | – |"
    n = lambda name: f"{detail[name]['survived']}/{detail[name]['trials']}"  # noqa: E731
    err = detail["trot vx=2"]["vx_mean_error"]
    return (f"| {label} | " + " | ".join(survived) + f" | {n('bound vx=1.5')}, {n('bound vx=2')} | "
            f"{n('push trot')}, {n('push bound')} | {'–' if err is None else format(err, '+.3f')} |")


def main(argv: list[str]) -> int:
    print("| run | " + " | ".join(f"survived {s}" for s in SETTINGS) + " | bound 1.5, 2 | push trot, bound | trot 2 m/s v_x error |")
    print("|---|" + "---|" * (len(SETTINGS) + 3))
    for arg in argv:
        label, _, folder = arg.partition("=")
        print(row(label, Path(folder)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
