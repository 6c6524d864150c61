"""The paper's two comparison tables (`dynaflow table sim-rollouts|mocap`): their entries and table.md.

Simulation Rollouts: Data, Vanilla, Guidance, Projection, Tracker, SA-State, SA-Rollout, DynaFlow.
Retargeted Motion Capture: Data, Vanilla, Guidance, Projection, Tracker, DynaFlow (state-only data: no SA).
Guidance, Projection and Tracker run on the Vanilla checkpoint; Guidance and Tracker with the
inverse-dynamics model (trained on Simulation Rollouts, the only data with actions). The run is
`dynaflow evaluate` with these entries (same files, same protocol) plus table.md.
"""

from __future__ import annotations

from pathlib import Path

from dynaflow_drake.eval.methods import MethodSpec

TABLE = "table.md"
CHECKPOINT_NAMES = {"vanilla": "Vanilla", "sa": "SA", "dynaflow": "DynaFlow"}  # how results.json names the checkpoints
# table -> (title, [(label, kind, checkpoint option)], default window source)
TABLES = {
    "sim-rollouts": ("Simulation Rollouts", [("Vanilla", "vanilla", "vanilla"), ("Guidance", "guidance", "vanilla"),
                                             ("Projection", "projection", "vanilla"), ("Tracker", "tracker", "vanilla"),
                                             ("SA-State", "sa-state", "sa"), ("SA-Rollout", "sa-rollout", "sa"),
                                             ("DynaFlow", "dynaflow", "dynaflow")], "held-out"),
    "mocap": ("Retargeted Motion Capture", [("Vanilla", "vanilla", "vanilla"), ("Guidance", "guidance", "vanilla"),
                                            ("Projection", "projection", "vanilla"), ("Tracker", "tracker", "vanilla"),
                                            ("DynaFlow", "dynaflow", "dynaflow")], "all"),
}


def table_methods(name: str, checkpoints: dict[str, Path], guidance: dict) -> dict[str, MethodSpec]:
    """The entries of a table: label -> MethodSpec on the given {vanilla, sa, dynaflow} checkpoints; guidance: its options."""
    out = {}
    for label, kind, option in TABLES[name][1]:
        options = guidance if kind == "guidance" else {}
        out[label] = MethodSpec(kind, checkpoints[option], CHECKPOINT_NAMES[option], options)
    return out


def markdown(results: dict, title: str) -> str:
    """The table: SAE and TRE (mean, median) and tracking survival per entry."""
    rows = [f"**{title}** (n = {results['protocol']['n_samples']} plans, {results['protocol']['windows']} windows)", "",
            "| method | SAE mean | SAE median | TRE mean | TRE median | tracked plans surviving |", "|---|---|---|---|---|---|"]
    for label, e in results["entries"].items():
        tre = e.get("tre")
        trk = e.get("tracking")
        rows.append(f"| {label} | {e['sae']['mean']:.3g} | {e['sae']['median']:.3g} | {tre['mean']:.3g} | {tre['median']:.3g} | "
                    if tre else f"| {label} | {e['sae']['mean']:.3g} | {e['sae']['median']:.3g} | – | – | ")
        rows[-1] += f"{trk['survived']}/{trk['runs']} |" if trk else "– |"
    return "\n".join(rows) + "\n"
