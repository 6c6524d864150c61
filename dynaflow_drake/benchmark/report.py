"""The closed-loop benchmark's table (markdown) and figure (commanded vs achieved v_x per gait)."""

from __future__ import annotations

import numpy as np

from dynaflow_drake.benchmark.metrics import TRACKED_VX
from dynaflow_drake.io import png_bytes


def _f(v, fmt: str) -> str:
    return "–" if v is None else format(v, fmt)


def _robot_lines(p: dict) -> list[str]:
    """The trials' added disturbances and the motors' friction compensation, as a paragraph (none: no lines)."""
    parts = [f"!{d['tag']} " + ", ".join(f"{k} {v}" for k, v in d.items() if k != "tag" and v not in (None, []))
             for d in p.get("disturbances", [])]
    if p.get("friction_compensation"):
        parts.append(f"the motors compensate {p['friction_compensation']} N·m of joint friction")
    return ["Every trial: " + "; ".join(parts) + ".", ""] if parts else []


def table_markdown(results: dict) -> str:
    """One row per (cell, checkpoint): survival, speed errors (mean / RMS), |drift|, contact score."""
    p = results["protocol"]
    c = p["controller"]
    lines = [f"# Closed-loop benchmark: grid {p['grid']}, {_seeds(p['seeds'])}, backend {p['backend']}", "",
             f"Controller: {c['actions_per_plan']} control ticks per plan ({1 / (c['actions_per_plan'] * p['control_dt']):.3g} Hz "
             f"replanning), {c['flow_steps']} flow step(s), latency {c['latency_ticks']} ticks"
             + (f", each action the mean of the last {c['ensemble_plans']} plans'" if c.get("ensemble_plans", 1) > 1 else "")
             + (", command feedback (gain {gain}, band {band}, limit {limit}, gaits {gaits})".format(**c["command_feedback"])
                if c.get("command_feedback") else "")
             + "".join(f", the {gait}'s oscillation gain " + " ".join(f"{legs} {g:g}" for legs, g in gains.items())
                       for gait, gains in c.get("oscillation_gain", {}).items())
             + "; the corridor cells run "
             "their scenario's open-loop chain.", "",
             *_robot_lines(p),
             f"Errors: achieved − commanded in the heading frame over the ticks after the {p['settle_s']:g} s settle "
             "and before a fall (mean / RMS; m/s, rad/s); measured: those ticks' total time over the seeds; fell at: "
             f"mean fall time of the seeds that fell; tracked: survived with a mean v_x error within ±{TRACKED_VX:g} m/s. "
             "Drift: mean |cross-track error| (m) against the commanded path. Contact: contact-pattern score (1 = the "
             "commanded gait's pairs exactly).", "",
             "Checkpoints: " + "; ".join(f"{c['name']} = {c['path']} ({c['method']}, step {c['step']}, "
                                         f"sha256 {c['sha256'][:12]})" for c in p["checkpoints"]), "",
             "| cell | checkpoint | survived | tracked | fell at (s) | measured (s) | v_x error | v_y error | ω_z error "
             "| drift (m) | contact | corridor |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results["cells"]:
        errs = [f"{_f(r[f'{a}_mean_error'], '+.3f')} / {_f(r[f'{a}_rms_error'], '.3f')}" for a in ("vx", "vy", "wz")]
        corridor = f"{r['corridor_passed']}/{r['trials']} passed" if "corridor_passed" in r else ""
        measured = r["counted_ticks"] * p["control_dt"]
        lines.append(f"| {r['cell']} | {r['checkpoint']} | {r['survived']}/{r['trials']} | {r['tracked']}/{r['trials']} "
                     f"| {_f(r['mean_fall_time'], '.2f')} "
                     f"| {measured:.2f} | " + " | ".join(errs) +
                     f" | {_f(r['drift_abs'], '.3f')} | {_f(r['contact_score'], '.2f')} | {corridor} |")
    lines += [""] + [f"{name}: survived {sum(r['survived'] for r in rows)}/{sum(r['trials'] for r in rows)}, tracked "
                     f"{sum(r['tracked'] for r in rows)}/{sum(r['trials'] for r in rows)}."
                     for name, rows in _by_checkpoint(results["cells"]).items()]
    lines += _chain_table(results)
    lines += ["", f"Wall time {results['wall_s']:.0f} s on {p['machine']['cpu']} ({p['machine']['jax_backend']})."]
    return "\n".join(lines) + "\n"


def _by_checkpoint(cells: list[dict]) -> dict:
    out: dict = {}
    for r in cells:
        out.setdefault(r["checkpoint"], []).append(r)
    return out


def _chain_table(results: dict) -> list[str]:
    """The corridor cells' open-loop chains: the corridor check on the executed and on the planned states, and how far
    the executed base left the planned one (xy, m)."""
    rows = [r for r in results["cells"] if "planned_corridor_passed" in r]
    if not rows:
        return []
    chain = results["protocol"].get("corridor_chain") or {}
    per = chain.get("actions_per_segment") or "16 (the horizon)"
    keep = chain.get("path_keeping")
    how = f"path keeping on a {keep['path']['type']} path" if keep else "the schedule's fixed command"
    out = ["", f"Open-loop chains ({per} actions per segment, {how}): up, reached the corridor's end, stayed inside "
           "until then, passed (both), on the executed states and on the chained plan's; max lateral offset (mean / "
           "worst seed); planned-vs-executed base xy divergence, max over the run and final (mean / worst seed).", "",
           "| cell | checkpoint | up | reached | inside | passed | planned: passed | max lateral (m) | divergence max (m) "
           "| divergence final (m) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = r["trials"]
        spread = [f"{_f(r.get(f'{k}_mean'), '.3f')} / {_f(r.get(f'{k}_worst'), '.3f')}"
                  for k in ("corridor_max_lateral", "divergence_max_xy", "divergence_final_xy")]
        out.append(f"| {r['cell']} | {r['checkpoint']} | {r['survived']}/{n} | {r['corridor_reached']}/{n} | "
                   f"{r['corridor_inside']}/{n} | {r['corridor_passed']}/{n} | {r['planned_corridor_passed']}/{n} | "
                   + " | ".join(spread) + " |")
    return out


def speed_figure_png(results: dict) -> bytes:
    """Per gait: commanded v_x (x) vs achieved mean v_x (y) of the straight tracking cells, one line per
    checkpoint (error bars: spread of the seeds' means, ±1 std; "k/n up" where some seeds fell), and the ideal diagonal."""
    import matplotlib  # matplotlib: only when the figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the figure is drawn

    rows = [r for r in results["cells"] if r["kind"] == "tracking" and not any(r["command"][1:])]
    gaits = list(dict.fromkeys(r["gait"] for r in rows))
    fig, axes = plt.subplots(1, max(len(gaits), 1), figsize=(4.2 * max(len(gaits), 1), 4.0), squeeze=False)
    for ax, gait in zip(axes[0], gaits):
        top = max(r["command"][0] for r in rows if r["gait"] == gait)
        ax.plot([0, top], [0, top], "k--", lw=0.8, label="ideal")
        for name in dict.fromkeys(r["checkpoint"] for r in rows):
            pts = [r for r in rows if r["gait"] == gait and r["checkpoint"] == name and r["vx_achieved"] is not None]
            spread = [np.std([t["vx_achieved"] for t in results["trials"] if t["checkpoint"] == name
                              and t["cell"] == r["cell"] and t["vx_achieved"] is not None]) for r in pts]
            line = ax.errorbar([r["command"][0] for r in pts], [r["vx_achieved"] for r in pts], yerr=spread, marker="o",
                               capsize=3, label=name)
            for r in pts:
                if r["survived"] < r["trials"]:  # measured only until the falls
                    ax.annotate(f"{r['survived']}/{r['trials']} up", (r["command"][0], r["vx_achieved"]), fontsize=7,
                                xytext=(4, -10), textcoords="offset points", color=line.lines[0].get_color())
        ax.set_title(gait)
        ax.set_xlabel("commanded v_x (m/s)")
        ax.set_ylabel("achieved v_x (m/s), after the settle")
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(f"Closed loop, grid {results['protocol']['grid']}, {_seeds(results['protocol']['seeds'])}", fontsize=9)
    fig.tight_layout()
    return png_bytes(fig)


def _seeds(seeds: list[int]) -> str:
    """'10 seeds' for seeds 0 .. 9, '10 seeds (10-19)' for any other consecutive run."""
    return f"{len(seeds)} seeds" + (f" ({seeds[0]}-{seeds[-1]})" if seeds and seeds[0] else "")

