"""`dynaflow data info`: what a dataset holds, how well its expert walked, and its feasibility under Φ."""

from __future__ import annotations

import numpy as np

from dynaflow_drake.data.command_gap import THRESHOLD, body_velocity, constant_command_windows, informative_fraction, windows_with_change
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.dataset import Dataset, dataset_hash
from dynaflow_drake.data.feasibility import replay_report
from dynaflow_drake.data.metrics import fell, tracking_error
from dynaflow_drake.data.verdict import dataset_verdict
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

COMMAND_NAMES = ("v_x", "v_y", "omega_z")
SPEED_BAND_EDGES = (-0.5, 0.0, 0.5, 1.0, 1.5)  # m/s: inner edges of the commanded-v_x bands of the gait-switch windows


def dataset_info(ds: Dataset, cfg: Go1Config, replay: int = 16, horizon: int = 16, smooth_seconds: float = 0.5,
                 seed: int = 0, progress: bool = False) -> dict:
    """Counts, durations, per-gait fall rate and tracking error, command ranges, command-informative windows,
    state coverage and (if replay > 0) replay errors.

    Per gait (fall rate, tracking) goes by each trajectory's first gait; coverage by the gait of each step.
    Windows (informative fraction, gait switches) are those of `horizon` steps, as in training.
    Tracking error: mean |v̄ - c| over the trajectories that did not fall, v̄ the heading-frame velocity
    averaged over smooth_seconds. Replay: `replay` trajectories drawn at random (seed), all if fewer.
    """
    falls = fell(ds.states, cfg)
    traj_gait = ds.gait[:, 0]
    window = max(1, int(round(smooth_seconds / cfg.control_dt)))
    per_gait = {}
    for gid in np.unique(traj_gait):
        sel = traj_gait == gid
        ok = sel & ~falls
        err = tracking_error(ds.states[ok], ds.commands[ok], window).mean(axis=0) if ok.any() else np.full(3, np.nan)
        per_gait[GAITS[gid]] = {"trajectories": int(sel.sum()), "fall_rate": float(falls[sel].mean()),
                                "tracking_error": dict(zip(COMMAND_NAMES, map(float, err)))}
    steps_dt = ds.meta.get("control_dt", cfg.control_dt)
    constant = constant_command_windows(ds.commands, ds.gait, horizon)
    info = {
        "trajectories": ds.n_trajectories, "steps": ds.n_steps, "control_dt": steps_dt,
        "seconds_per_trajectory": ds.n_steps * steps_dt, "hours": ds.n_trajectories * ds.n_steps * steps_dt / 3600.0,
        "has_actions": ds.actions is not None, "fall_rate": float(falls.mean()) if falls.size else 0.0,
        "per_gait": per_gait,
        "commands": {n: [float(ds.commands[..., i].min()), float(ds.commands[..., i].max())] for i, n in enumerate(COMMAND_NAMES)},
        "tracking_smooth_seconds": smooth_seconds,
        "command_informative": {"fraction": informative_fraction(ds.states, ds.commands, horizon), "threshold": THRESHOLD,
                                "horizon": horizon},
        "constant_command_windows": float(constant.mean()) if constant.size else float("nan"),
        "coverage": coverage(ds, horizon),
        "dataset_hash": dataset_hash(ds),
        "meta": {k: ds.meta.get(k) for k in ("format_version", "source", "expert", "precision", "seed", "created_at", "model_hash", "simulator")},
    }
    idx = None
    if replay and ds.actions is not None:
        rng = np.random.default_rng(seed)
        k = ds.n_trajectories if replay < 0 else min(replay, ds.n_trajectories)
        idx = np.sort(rng.choice(ds.n_trajectories, k, replace=False))
        info["feasibility"] = replay_report(ds, idx, cfg, min(horizon, ds.n_steps - 1), progress=progress)
    info["verdict"] = dataset_verdict(ds, cfg, info.get("feasibility"), idx)
    return info


def coverage(ds: Dataset, horizon: int) -> dict:
    """State coverage: per gait (of each step), percentiles of the body-frame v_x, |v_y|, |ω_z| and base tilt;
    the fraction of H-step windows that contain a gait switch (all, and per band of the commanded v_x at the
    window's first step) and of trajectories that start at rest."""
    v = body_velocity(ds.states.astype(np.float64))
    tilt = np.degrees(np.arccos(np.clip(S.base_up_z(ds.states.astype(np.float64)), -1.0, 1.0)))
    pct = lambda a: dict(zip(("p5", "p50", "p95"), map(float, np.percentile(a, [5, 50, 95]))))
    per_gait = {}
    for gid in np.unique(ds.gait):
        m = ds.gait == gid
        per_gait[GAITS[gid]] = {"steps": float(m.mean()), "v_x": pct(v[..., 0][m]), "abs_v_y": pct(np.abs(v[..., 1][m])),
                                "abs_omega_z": pct(np.abs(v[..., 2][m])), "tilt_deg": pct(tilt[m])}
    n = ds.n_steps - horizon
    switch = np.concatenate([np.zeros((ds.n_trajectories, 1), bool), ds.gait[:, 1:] != ds.gait[:, :-1]], axis=1)
    windows = windows_with_change(switch, horizon, horizon)  # a switch at steps t+1 … t+H
    at_rest = np.abs(ds.states[:, 0, S.BASE_LINVEL.start:]).max(axis=-1) < 1e-6
    return {"per_gait": per_gait, "gait_switch_windows": float(windows.mean()) if windows.size else float("nan"),
            "gait_switch_windows_by_vx": switch_windows_by_speed(ds.commands[:, :max(n, 0), 0], windows),
            "trajectories_with_gait_switch": float(switch.any(axis=1).mean()), "starts_at_rest": float(at_rest.mean())}


def switch_windows_by_speed(command_vx: np.ndarray, windows: np.ndarray) -> list[dict]:
    """Per band of the commanded v_x (SPEED_BAND_EDGES; lo/hi None where open) of each window's first step: the share
    of all windows in the band and the fraction of the band's windows that hold a gait switch."""
    band = np.digitize(command_vx, SPEED_BAND_EDGES) if windows.size else np.zeros((0,), int)
    edges = (None, *SPEED_BAND_EDGES, None)
    rows = []
    for b in range(len(edges) - 1):
        m = band == b
        rows.append({"lo": edges[b], "hi": edges[b + 1], "windows": float(m.mean()) if m.size else 0.0,
                     "with_switch": float(windows[m].mean()) if m.any() else float("nan")})
    return rows


def format_info(info: dict, path: str) -> str:
    """A readable table of dataset_info output."""
    m = info["meta"]
    lines = [
        f"dataset {path}",
        f"  source {m['source']}, expert {m['expert']}, precision {m['precision']}, seed {m['seed']}, created {m['created_at']}",
        f"  model hash {str(m['model_hash'])[:12]}…, data hash {info['dataset_hash'][:12]}…",
        f"  {info['trajectories']} trajectories x {info['steps']} steps at {info['control_dt']} s "
        f"({info['seconds_per_trajectory']:.2f} s each, {info['hours']:.2f} h), actions: {'yes' if info['has_actions'] else 'no'}",
        "  commands: " + ", ".join(f"{n} [{lo:+.2f}, {hi:+.2f}]" for n, (lo, hi) in info["commands"].items()),
        f"  fall rate {100 * info['fall_rate']:.1f} %",
        f"  {'gait':<8}{'trajectories':>13}{'fall %':>8}   (by first gait) tracking error (smoothed {info['tracking_smooth_seconds']} s): v_x, v_y, omega_z",
    ]
    for g, row in info["per_gait"].items():
        e = row["tracking_error"]
        lines.append(f"  {g:<8}{row['trajectories']:>13}{100 * row['fall_rate']:>8.1f}   "
                     f"{e['v_x']:.3f} m/s, {e['v_y']:.3f} m/s, {e['omega_z']:.3f} rad/s")
    ci, cov = info["command_informative"], info["coverage"]
    lines += [
        f"  command-informative windows (|command - body velocity of x0| > {ci['threshold']} in v_x, v_y or omega_z, "
        f"H={ci['horizon']}): {100 * ci['fraction']:.1f} %; windows whose command and gait hold to their last action "
        f"(constant_command_windows): {100 * info['constant_command_windows']:.1f} %",
        f"  coverage: {100 * cov['gait_switch_windows']:.1f} % of windows and {100 * cov['trajectories_with_gait_switch']:.1f} % "
        f"of trajectories hold a gait switch; {100 * cov['starts_at_rest']:.1f} % of trajectories start at rest",
        "  gait-switch windows per commanded v_x at the window's start (m/s): "
        + ", ".join(_band_text(r) for r in cov["gait_switch_windows_by_vx"]),
        f"  {'gait':<8}{'steps %':>8}   body v_x p5/p50/p95 (m/s)   |v_y| p95   |omega_z| p95   tilt p50/p95 (deg)",
    ]
    for g, c in cov["per_gait"].items():
        vx, t = c["v_x"], c["tilt_deg"]
        lines.append(f"  {g:<8}{100 * c['steps']:>8.1f}   {vx['p5']:+.2f} / {vx['p50']:+.2f} / {vx['p95']:+.2f}"
                     f"{c['abs_v_y']['p95']:>15.2f}{c['abs_omega_z']['p95']:>16.2f}   {t['p50']:.1f} / {t['p95']:.1f}")
    if "feasibility" in info:
        f = info["feasibility"]
        o, c, w = f["one_step"], f["one_step_mujoco_c_float64"], f["window"]
        lines += [
            f"  feasibility under Φ (replay of {f['trajectories']} trajectories):",
            f"    one-step ||f(x_t,u_t) - x_t+1||: mean {o['mean']:.2e}, p99 {o['p99']:.2e}, max {o['max']:.2e}",
            f"    same transitions in MuJoCo C float64: mean {c['mean']:.2e}, p99 {c['p99']:.2e}, max {c['max']:.2e}",
            f"    H={w['horizon']} open-loop window ({w['windows']} windows): mean {w['mean']:.2e}, max {w['max']:.2e}, "
            f"mean at step H {w['mean_by_step'][-1]:.2e}",
        ]
    lines.append(f"  verdict: {info['verdict']['text']}")
    return "\n".join(lines)


def _band_text(row: dict) -> str:
    name = f"< {row['hi']:g}" if row["lo"] is None else f">= {row['lo']:g}" if row["hi"] is None else f"[{row['lo']:g}, {row['hi']:g})"
    share = "-" if np.isnan(row["with_switch"]) else f"{100 * row['with_switch']:.1f} %"
    return f"{name} {share} (of {100 * row['windows']:.0f} % of windows)"
