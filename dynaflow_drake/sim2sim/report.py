"""The sim2sim figure (base height, pitch and x of both plants, per controller) and the printed tables."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure

from dynaflow_drake.robot import state as S

PLANT_STYLE = {"mujoco": dict(color="tab:blue", linestyle="-", label="MuJoCo"),
               "drake": dict(color="tab:orange", linestyle="--", label="Drake")}
TABLE_ROWS = (("survived", "survived (fraction of seeds)", "{:.2f}"), ("distance", "distance (m)", "{:.2f}"),
              ("mean_forward_speed", "mean forward speed (m/s)", "{:.2f}"),
              ("commanded_forward_speed", "commanded forward speed (m/s)", "{:.2f}"),
              ("forward_speed_rmse", "forward speed RMSE (m/s)", "{:.2f}"),
              ("lateral_deviation", "lateral deviation (m)", "{:.2f}"),
              ("contact_pattern_score", "contact-pattern score", "{:.2f}"),
              ("touchdowns_per_s", "touchdowns per foot per s", "{:.2f}"),
              ("feet_in_contact_mean", "feet in contact (mean)", "{:.2f}"),
              ("base_height_mean", "base height mean (m)", "{:.3f}"), ("base_height_std", "base height std (m)", "{:.3f}"),
              ("base_height_min", "base height min (m)", "{:.3f}"),
              ("pitch_mean_deg", "pitch mean (deg)", "{:.2f}"), ("pitch_std_deg", "pitch std (deg)", "{:.2f}"),
              ("max_abs_pitch_deg", "max |pitch| (deg)", "{:.2f}"),
              ("plant_realtime_factor", "plant realtime factor (wall)", "{:.1f}"),
              ("cpu_realtime_factor", "realtime factor (CPU time)", "{:.1f}"))


def figure(traces: dict) -> bytes:
    """PNG: rows base height / pitch / x, one column per controller, both plants overlaid. traces[controller][plant]
    = {"time", "states"} of one run."""
    controllers = list(traces)
    fig = Figure(figsize=(5.5 * len(controllers), 8), constrained_layout=True)
    ax = np.asarray(fig.subplots(3, len(controllers), sharex=True, squeeze=False))
    for col, controller in enumerate(controllers):
        for plant, run in traces[controller].items():
            t, X = run["time"], run["states"]
            style = PLANT_STYLE[plant]
            ax[0, col].plot(t, X[:, 2], **style)
            ax[1, col].plot(t, np.degrees(S.pitch(X)), **style)
            ax[2, col].plot(t, X[:, 0], **style)
        ax[0, col].set_title(controller)
        ax[2, col].set_xlabel("time (s)")
        ax[0, col].legend(loc="lower right")
    for row, label in enumerate(("base height (m)", "pitch (deg, + nose down)", "base x (m)")):
        ax[row, 0].set_ylabel(label)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def mean_over_seeds(runs: list[dict]) -> dict:
    """Seed means of the numeric summary fields (None where any seed has none)."""
    out = {}
    for key in runs[0]:
        values = [r[key] for r in runs]
        if all(isinstance(v, (bool, int, float)) and v is not None for v in values):
            out[key] = float(np.mean([float(v) for v in values]))
    return out


def closed_loop_table(means: dict) -> str:
    """Markdown table: one row per metric, one column per controller and plant. means[controller][plant] = dict."""
    cols = [(c, p) for c in means for p in means[c]]
    lines = ["| metric | " + " | ".join(f"{c} / {p}" for c, p in cols) + " |", "|---|" + "---:|" * len(cols)]
    for key, label, fmt in TABLE_ROWS:
        cells = [fmt.format(means[c][p][key]) if means[c][p].get(key) is not None else "–" for c, p in cols]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def gap_table(gap: dict) -> str:
    """Markdown table of group_gap's result."""
    lines = ["| state group | RMS gap | RMS one-step change | gap / change |", "|---|---:|---:|---:|"]
    for name, g in gap.items():
        rel = f"{g['relative']:.2f}" if g["relative"] is not None else "–"
        lines.append(f"| {name} | {g['rms_gap']:.3g} | {g['rms_step_change']:.3g} | {rel} |")
    o = gap["orientation"]
    lines.append(f"\norientation gap as an angle: mean {o['angle_deg_mean']:.3f} deg, p95 {o['angle_deg_p95']:.3f} deg")
    return "\n".join(lines)
