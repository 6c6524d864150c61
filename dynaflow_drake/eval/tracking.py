"""Tracking check: follow each plan in simulation with the numerical inverse-dynamics solver.

From x0, step i solves u_i = ID(sim state, plan state i) with dynaflow_drake.eval.sae and applies it
with Φ's one-step f, chaining from the simulated state (DDAT's closest-admissible trajectory). A
run fails at the first simulated state below Go1Config.fail_height_tracking or with the base
z-axis's vertical component below fail_min_up_z (robot.state.failed); its later steps are NaN.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval.report import save_figure
from dynaflow_drake.eval.sae import reached_states, solve_inverse_dynamics
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

TRACKING = "tracking.png"


def track(cfg: Go1Config, x0, plans, progress: bool = False, **solver_kwargs) -> dict:
    """Track plans (B, H, 37) from x0 (B, 37); all B are solved together at every step.

    Returns states (B, H, 37) (NaN after a failure), actions (B, H, 12), failed_at (B,) (the index of
    the first failed state, -1 if none) and survival (B,) (fraction of the H steps before the failure).
    """
    x0, plans = np.asarray(x0, np.float64), np.asarray(plans, np.float64)
    S.check_state(x0, "x0", batch=True)
    if plans.ndim != 3 or plans.shape[0] != x0.shape[0] or plans.shape[-1] != S.STATE_DIM:
        raise UserInputError(f"plans: expected shape ({x0.shape[0]}, H, 37), got {plans.shape}")
    B, H = plans.shape[:2]
    precision = solver_kwargs.get("precision", "float32")
    states = np.full((B, H, S.STATE_DIM), np.nan)
    actions = np.full((B, H, S.ACTION_DIM), np.nan)
    failed_at = np.full(B, -1)
    x = x0
    for i in tqdm(range(H), desc="tracking", unit="step", disable=not progress):
        u, _ = solve_inverse_dynamics(cfg, x, plans[:, i], batch=B, **solver_kwargs)
        x = np.asarray(reached_states(cfg, x, u, precision, B), np.float64)
        alive = failed_at < 0
        states[alive, i], actions[alive, i] = x[alive], u[alive]
        failed_at[alive & S.failed(x, cfg.fail_height_tracking, cfg.fail_min_up_z)] = i
    survival = np.where(failed_at < 0, H, failed_at) / H
    return {"states": states, "actions": actions, "failed_at": failed_at, "survival": survival}


def survival_summary(result: dict) -> dict:
    """results.json block of one entry's tracking: runs, how many survived, mean survival fraction, failure steps."""
    failed_at = result["failed_at"]
    return {"runs": int(failed_at.size), "survived": int((failed_at < 0).sum()),
            "survival_mean": float(result["survival"].mean()), "failed_at_step": failed_at.tolist()}


def tracking_plot(cfg: Go1Config, x0: dict, tracked: dict, path) -> None:
    """Base height and pitch vs time, one column per entry, 'x' at each failure.

    x0: label -> (K, 37) start states; tracked: label -> track() result.
    """
    import matplotlib  # matplotlib: only when the figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the figure is drawn

    labels = list(tracked)
    fig, axes = plt.subplots(2, len(labels), figsize=(3.2 * len(labels), 5.0), sharex=True, sharey="row", squeeze=False)
    for col, label in enumerate(labels):
        res = tracked[label]
        traj = np.concatenate([np.asarray(x0[label])[:, None], res["states"]], axis=1)  # (K, H+1, 37)
        t = cfg.control_dt * np.arange(traj.shape[1])
        series = (traj[..., 2], np.degrees(S.pitch(traj)))
        for row, values in enumerate(series):
            ax = axes[row, col]
            for k in range(traj.shape[0]):
                line, = ax.plot(t, values[k], lw=1.2)
                j = res["failed_at"][k]
                if j >= 0:
                    ax.plot(t[j + 1], values[k, j + 1], "x", color=line.get_color(), ms=9, mew=2)
            ax.grid(alpha=0.3)
        axes[0, col].axhline(cfg.fail_height_tracking, color="k", ls="--", lw=0.8)
        axes[0, col].set_title(f"{label}: {int((res['failed_at'] < 0).sum())}/{len(res['failed_at'])} survive")
        axes[1, col].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("base height (m)")
    axes[1, 0].set_ylabel("pitch (deg)")
    fig.suptitle("Plans tracked with the inverse-dynamics solver ('x': failure)")
    fig.tight_layout()
    save_figure(fig, path)
