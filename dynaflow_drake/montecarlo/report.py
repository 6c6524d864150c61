"""Survival rates with 95 % Wilson intervals (summary.json), the printed table, the survival bars and the
survival/distance curves against each sweep's values."""

from __future__ import annotations

import math

from dynaflow_drake.io import png_bytes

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


def summarize(records: list[dict], configs, points, trials: int, sweeps=()) -> dict:
    """summary.json: per method, cell and sweep point, trials, survivors, survival rate and its 95 % Wilson
    interval, mean fall time and distance; with sweeps, `curves`: those figures against each sweep's values."""
    rows = []
    for c in configs:
        for pt in points:
            rs = [r for r in records if r["method"] == c.method and r["cell"] == c.cell and r.get("point", "-") == pt.label]
            k = sum(r["survived"] for r in rs)
            lo, hi = wilson(k, len(rs))
            falls = [r["fall_time"] for r in rs if not r["survived"] and r["fall_time"] is not None]
            dist = [r["distance"] for r in rs if r.get("distance") is not None]
            rows.append({"method": c.method, "cell": c.cell, "point": pt.label, "sweep": pt.sweep, "value": pt.value,
                         "actions_per_plan": c.actions_per_plan, "flow_steps": c.flow_steps, "latency_ticks": c.latency_ticks,
                         "checkpoint": c.checkpoint, "trials": len(rs), "survived": k,
                         "survival_rate": k / len(rs) if rs else None, "ci95": [lo, hi],
                         "mean_fall_time": sum(falls) / len(falls) if falls else None,
                         "mean_distance": sum(dist) / len(dist) if dist else None})
    summary = {"trials_per_config": trials, "configs": rows}
    if sweeps:
        summary["curves"] = {s.name: _curve(s, rows, configs) for s in sweeps}
    return summary


def _curve(sweep, rows: list[dict], configs) -> dict:
    """One sweep's figures per (method, cell), in the order of its values."""
    series = []
    for c in configs:
        pts = [r for r in rows if r["method"] == c.method and r["cell"] == c.cell and r["sweep"] == sweep.name]
        series.append({"method": c.method, "cell": c.cell, **{k: [r[k] for r in pts] for k in
                       ("trials", "survived", "survival_rate", "ci95", "mean_distance")}})
    return {"disturbance": type(sweep.entry).__name__, "field": sweep.field, "values": list(sweep.values), "series": series}


def table(summary: dict) -> str:
    """The summary as a fixed-width text table (distance: mean forward distance of the trials, m)."""
    points = any(r.get("point", "-") != "-" for r in summary["configs"])
    width = max([5] + [len(r.get("point", "-")) for r in summary["configs"]]) + 1
    head = f"{'point':<{width}}" if points else ""
    lines = [f"{'method':<10} {'cell':<12} {head}{'survived':>10} {'rate':>7}  {'95% CI':<16} {'distance':>8}"]
    for r in summary["configs"]:
        rate = "-" if r["survival_rate"] is None else f"{r['survival_rate']:.3f}"
        ci = f"[{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]"
        dist = "-" if r.get("mean_distance") is None else f"{r['mean_distance']:.2f}"
        point = f"{r['point']:<{width}}" if points else ""
        lines.append(f"{r['method']:<10} {r['cell']:<12} {point}{r['survived']:>4}/{r['trials']:<5} {rate:>7}  {ci:<16} {dist:>8}")
    return "\n".join(lines)


def figure_png(summary: dict) -> bytes:
    """Grouped bars: survival per grid cell (x) for each method, with Wilson 95 % error bars (PNG bytes)."""
    import matplotlib  # matplotlib: only when the figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the figure is drawn

    rows = summary["configs"]
    label = (lambda r: r["cell"]) if all(r.get("point", "-") == "-" for r in rows) else (lambda r: f"{r['cell']} {r['point']}")
    cells = list(dict.fromkeys(label(r) for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(cells) * len(methods)), 3.5))
    for j, m in enumerate(methods):
        xs, ys, err = [], [], [[], []]
        for r in rows:
            if r["method"] == m and r["survival_rate"] is not None:
                p = r["survival_rate"]
                xs.append(cells.index(label(r)) + (j - (len(methods) - 1) / 2) * width)
                ys.append(100 * p)
                err[0].append(100 * (p - r["ci95"][0]))
                err[1].append(100 * (r["ci95"][1] - p))
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=m)
    ax.set_xticks(range(len(cells)), cells, rotation=20 if len(cells) < 8 else 60, fontsize=8 if len(cells) < 8 else 6)
    ax.set_ylim(0, 105)
    ax.set_ylabel("survival (%)")
    ax.set_title(f"Push recovery: {summary['trials_per_config']} trials per configuration, 95 % Wilson CI", fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return png_bytes(fig)


def curves_png(summary: dict) -> bytes:
    """Per sweep (columns): survival (%, Wilson 95 % error bars) and mean distance (m) against the swept value,
    one line per method and cell (PNG bytes)."""
    import matplotlib  # matplotlib: only when the figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the figure is drawn

    curves = summary["curves"]
    fig, axes = plt.subplots(2, len(curves), figsize=(3.2 * len(curves), 5.0), squeeze=False, sharex="col")
    for j, (name, curve) in enumerate(curves.items()):
        top, bottom = axes[0, j], axes[1, j]
        for s in curve["series"]:
            xs = [x for x, p in zip(curve["values"], s["survival_rate"]) if p is not None]
            ps = [p for p in s["survival_rate"] if p is not None]
            cis = [ci for ci, p in zip(s["ci95"], s["survival_rate"]) if p is not None]
            err = [[100 * (p - ci[0]) for p, ci in zip(ps, cis)], [100 * (ci[1] - p) for p, ci in zip(ps, cis)]]
            label = s["method"] if len({t["cell"] for t in curve["series"]}) == 1 else f"{s['method']} {s['cell']}"
            top.errorbar(xs, [100 * p for p in ps], yerr=err, marker="o", capsize=3, label=label)
            ds = [(x, d) for x, d in zip(curve["values"], s["mean_distance"]) if d is not None]
            bottom.plot([x for x, _ in ds], [d for _, d in ds], marker="o", label=label)
        top.set_title(f"{name}: !{curve['disturbance']}", fontsize=9)
        top.set_ylim(-5, 105)
        bottom.set_xlabel(curve["field"])
        if j == 0:
            top.set_ylabel("survival (%)")
            bottom.set_ylabel("distance (m)")
            top.legend(fontsize=7)
    fig.suptitle(f"{summary['trials_per_config']} trials per point, 95 % Wilson CI", fontsize=9)
    fig.tight_layout()
    return png_bytes(fig)
