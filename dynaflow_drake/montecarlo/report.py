"""Survival rates with 95 % Wilson intervals (summary.json), the printed table and the survival figure."""

from __future__ import annotations

import io
import math

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of k successes in n trials."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    denom = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At k = 0 or k = n the bound is exactly 0 or 1; rounding must not put p outside its interval.
    return (0.0 if k == 0 else max(0.0, center - half)), (1.0 if k == n else min(1.0, center + half))


def summarize(records: list[dict], configs, trials: int) -> dict:
    """summary.json: per method and cell, trials, survivors, survival rate and its 95 % Wilson interval."""
    rows = []
    for c in configs:
        rs = [r for r in records if r["method"] == c.method and r["cell"] == c.cell]
        k = sum(r["survived"] for r in rs)
        lo, hi = wilson(k, len(rs))
        falls = [r["fall_time"] for r in rs if not r["survived"] and r["fall_time"] is not None]
        dist = [r["distance"] for r in rs if r.get("distance") is not None]
        rows.append({"method": c.method, "cell": c.cell, "actions_per_plan": c.actions_per_plan, "flow_steps": c.flow_steps,
                     "checkpoint": c.checkpoint, "trials": len(rs), "survived": k,
                     "survival_rate": k / len(rs) if rs else None, "ci95": [lo, hi],
                     "mean_fall_time": sum(falls) / len(falls) if falls else None,
                     "mean_distance": sum(dist) / len(dist) if dist else None})
    return {"trials_per_config": trials, "configs": rows}


def table(summary: dict) -> str:
    """The summary as a fixed-width text table (distance: mean forward distance of the trials, m)."""
    lines = [f"{'method':<10} {'cell':<12} {'survived':>10} {'rate':>7}  {'95% CI':<16} {'distance':>8}"]
    for r in summary["configs"]:
        rate = "-" if r["survival_rate"] is None else f"{r['survival_rate']:.3f}"
        ci = f"[{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]"
        dist = "-" if r.get("mean_distance") is None else f"{r['mean_distance']:.2f}"
        lines.append(f"{r['method']:<10} {r['cell']:<12} {r['survived']:>4}/{r['trials']:<5} {rate:>7}  {ci:<16} {dist:>8}")
    return "\n".join(lines)


def figure_png(summary: dict) -> bytes:
    """Grouped bars: survival per grid cell (x) for each method, with Wilson 95 % error bars (PNG bytes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["configs"]
    cells = list(dict.fromkeys(r["cell"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(cells) * len(methods)), 3.5))
    for j, m in enumerate(methods):
        xs, ys, err = [], [], [[], []]
        for r in rows:
            if r["method"] == m and r["survival_rate"] is not None:
                p = r["survival_rate"]
                xs.append(cells.index(r["cell"]) + (j - (len(methods) - 1) / 2) * width)
                ys.append(100 * p)
                err[0].append(100 * (p - r["ci95"][0]))
                err[1].append(100 * (r["ci95"][1] - p))
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=m)
    ax.set_xticks(range(len(cells)), cells, rotation=20)
    ax.set_ylim(0, 105)
    ax.set_ylabel("survival (%)")
    ax.set_title(f"Push recovery: {summary['trials_per_config']} trials per configuration, 95 % Wilson CI", fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()
