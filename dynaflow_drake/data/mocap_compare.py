"""Before vs after: the diagnostics of several state trajectories (e.g. a retargeted clip and DynaFlow's feasible
rollouts from its first state) side by side, and one PNG of their lowest foot clearance, pitch and contacts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from dynaflow_drake.data.gait_order import cyclic_order, strides_in_order
from dynaflow_drake.data.mocap_diagnostics import PLOT_DPI, series, summarize, touchdowns
from dynaflow_drake.io import png_bytes, write_bytes_atomic
from dynaflow_drake.robot.config import LEGS, Go1Config
from dynaflow_drake.robot.state import failed


def compare(cfg: Go1Config, trajectories: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """({label: summary}, {label: series}) of each (T, 37) state trajectory (no SAE). Each summary also holds
    `up_s` (time before the first state that fails the tracking criteria; the whole span if none) and `gait`: the
    first trajectory's cyclic touchdown order (the reference, e.g. the clip), the longest run of strides in that
    order and the number of flight phases (frames with no foot in contact, counted as runs)."""
    ser = {label: series(cfg, np.asarray(x, dtype=np.float64)) for label, x in trajectories.items()}
    order = cyclic_order(touchdowns(next(iter(ser.values()))["contacts"])) if ser else None
    out = {}
    for label, x in trajectories.items():
        s = ser[label]
        down = np.nonzero(failed(np.asarray(x), cfg.fail_height_tracking, cfg.fail_min_up_z))[0]
        flight = ~s["contacts"].any(axis=1)
        out[label] = {**summarize(s), "up_s": float(s["time"][down[0]] if len(down) else s["time"][-1]),
                      "gait": {"reference_order": " ".join(order) if order else None,
                               "strides_in_order": strides_in_order(touchdowns(s["contacts"]), order),
                               "flight_phases": int(np.sum(flight[1:] & ~flight[:-1]) + flight[0]) if len(flight) else 0}}
    return out, ser


def plot_comparison(ser: dict[str, dict], path, title: str = "") -> None:
    """PNG (atomic write): lowest foot clearance with penetration below 0, pitch, and each trajectory's contacts."""
    fig = Figure(figsize=(9, 4 + 1.2 * len(ser)), constrained_layout=True)
    ax = fig.subplots(2 + len(ser), 1, sharex=True, height_ratios=[2, 2] + [1] * len(ser))
    for label, s in ser.items():
        ax[0].plot(s["time"], 100 * s["clearance"].min(axis=1), lw=1, label=label)
        ax[1].plot(s["time"], s["pitch_deg"], lw=1, label=f"{label} (p2p {np.ptp(s['pitch_deg']):.1f}°)")
    ax[0].axhspan(ax[0].get_ylim()[0], 0, color="tab:red", alpha=0.15, label="in the floor")
    ax[0].axhline(0, color="black", lw=0.8)
    ax[0].set_ylabel("lowest foot clearance (cm)")
    ax[1].set_ylabel("pitch (deg, + nose down)")
    for a in ax[:2]:
        a.legend(loc="upper right", fontsize="small")
    for a, (label, s) in zip(ax[2:], ser.items()):
        t = s["time"]
        dt = t[1] - t[0] if len(t) > 1 else 1.0
        for i in range(len(LEGS)):
            a.broken_barh([(x, dt) for x in t[s["contacts"][:, i]]], (i - 0.4, 0.8), color="black")
        a.set_yticks(range(len(LEGS)), LEGS, fontsize="small")
        a.invert_yaxis()
        a.set_ylabel(label, fontsize="small")
    ax[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    write_bytes_atomic(Path(path), png_bytes(fig, dpi=PLOT_DPI))
