"""The benchmark report: summary statistics of SAE and TRE per entry, results.json and the box plot.

An entry is one state trajectory source: "Data" (the reference windows themselves), a DynaFlow or
Vanilla checkpoint (its sampled states), or one of the two variants of a State-Action checkpoint
("NAME-State", its predicted states; "NAME-Rollout", Φ(x0, its predicted actions)).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from dynaflow_drake.eval.sae import reached_states, solve_inverse_dynamics
from dynaflow_drake.io import png_bytes, write_bytes_atomic, write_json_atomic
from dynaflow_drake.robot import state as S

QUARTILES = (25, 50, 75)
SAE_COLOR, TRE_COLOR = "tab:red", "tab:blue"
BOX_PLOT = "sae_tre.png"
RESULTS = "results.json"
ARRAYS = "metrics.npz"


def summary(values) -> dict:
    """Mean, std, median, quartiles, extremes and count of a 1-D sample (NaN-free)."""
    v = np.asarray(values, np.float64).ravel()
    q1, median, q3 = np.percentile(v, QUARTILES)
    return {"mean": float(v.mean()), "std": float(v.std()), "median": float(median), "q1": float(q1), "q3": float(q3),
            "min": float(v.min()), "max": float(v.max()), "count": int(v.size)}


def admissibility(cfg, x0, states, batch: int, **solver_kwargs) -> tuple[np.ndarray, dict]:
    """SAE of every transition x0 -> states[:, 0] -> ... -> states[:, H-1] of (n, H, 37) plans from x0 (n, 37).

    Returns the SAE (n, H) (dynaflow_drake.eval.sae's residual norm) and its per-group breakdown
    {group: (n, H)}: the L2 norm of the same residual x_{i+1} - f(x_i, ID) restricted to each state group.
    All n*H transitions are solved together, in chunks of `batch`.
    """
    states = np.asarray(states)
    n, H = states.shape[:2]
    prev = np.concatenate([np.asarray(x0)[:, None], states[:, :-1]], axis=1).reshape(-1, S.STATE_DIM)
    nxt = states.reshape(-1, S.STATE_DIM)
    u, _ = solve_inverse_dynamics(cfg, prev, nxt, batch=batch, **solver_kwargs)
    # SAE and its groups from one evaluation of f at ID (the solver's own residual differs by float32 rounding).
    reached = reached_states(cfg, prev, u, solver_kwargs.get("precision", "float32"), batch)
    residual = (nxt - reached).reshape(n, H, S.STATE_DIM)
    sae = np.linalg.norm(residual, axis=-1)
    return sae, {g: np.linalg.norm(residual[..., sl], axis=-1) for g, sl in S.GROUPS.items()}


def entry_metrics(sae_values, sae_groups: dict, tre_values=None, tre_groups: dict | None = None, speed_bias=None) -> dict:
    """The results.json block of one entry: statistics of SAE (per transition) and TRE (per sample), with group
    breakdowns, and of the speed bias (per sample) when given."""
    block = {"sae": summary(sae_values), "sae_by_group": {g: summary(v) for g, v in sae_groups.items()}}
    if tre_values is not None:
        block["tre"] = summary(tre_values)
        block["tre_by_group"] = {g: summary(v) for g, v in (tre_groups or {}).items()}
    if speed_bias is not None:
        block["speed_bias"] = summary(speed_bias)
    return block


def box_plot(samples: dict[str, dict], path: Path, log_y: bool = False) -> None:
    """SAE (red, left axis) and TRE (blue, right axis) boxes per entry, each mean annotated above its box.

    samples: label -> {"sae": values, "tre": values or None}. Whiskers span 1.5 IQR; outliers are not
    drawn (the annotated mean includes them).
    """
    import matplotlib  # matplotlib: only when the figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the figure is drawn

    labels = list(samples)
    x = np.arange(len(labels))
    offset, width = 0.2, 0.32
    fig, ax_sae = plt.subplots(figsize=(max(5.0, 1.6 * len(labels)), 4.0))
    ax_tre = ax_sae.twinx()
    for ax, key, color, dx in ((ax_sae, "sae", SAE_COLOR, -offset), (ax_tre, "tre", TRE_COLOR, offset)):
        present = [i for i, label in enumerate(labels) if samples[label].get(key) is not None]
        if not present:
            continue
        data = [np.asarray(samples[labels[i]][key], np.float64).ravel() for i in present]
        ax.boxplot(data, positions=x[present] + dx, widths=width, showfliers=False, patch_artist=True,
                   boxprops={"facecolor": color, "alpha": 0.35, "edgecolor": color}, medianprops={"color": color},
                   whiskerprops={"color": color}, capprops={"color": color})
        if log_y:
            ax.set_yscale("log")
        tops = []
        for i, values in zip(present, data):
            q1, q3 = np.percentile(values, [25, 75])
            tops.append(values[values <= q3 + 1.5 * (q3 - q1)].max())  # the upper whisker's end
            ax.annotate(f"{values.mean():.3g}", (x[i] + dx, tops[-1]), textcoords="offset points", xytext=(0, 4),
                        ha="center", fontsize=8, color=color, annotation_clip=False)
        ax.set_ylabel(key.upper(), color=color)
        ax.tick_params(axis="y", colors=color)
        ax.margins(y=0.12)
        if not log_y:  # room for the labels above the highest whisker
            ax.set_ylim(top=max(ax.get_ylim()[1], 1.12 * max(tops)))
    long_labels = max(len(label) for label in labels) > 12
    ax_sae.set_xticks(x, labels, rotation=20 if long_labels else 0, ha="right" if long_labels else "center")
    ax_sae.set_xlim(-0.6, len(labels) - 0.4)
    ax_sae.grid(axis="y", alpha=0.3)
    ax_sae.set_title("SAE (red) and TRE (blue) per method; mean above each box")
    fig.tight_layout()
    save_figure(fig, path)


def save_figure(fig, path: Path) -> None:
    """Write a matplotlib figure as PNG atomically and close it."""
    write_bytes_atomic(Path(path), png_bytes(fig, dpi=130))


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """The per-transition SAE and per-sample TRE values behind the statistics, as an .npz (atomic)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(Path(path), buf.getvalue())


def write_results(path: Path, results: dict) -> None:
    """results.json, written atomically."""
    write_json_atomic(Path(path), results)
