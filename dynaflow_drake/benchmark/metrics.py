"""Per-trial closed-loop metrics from the states x_k at the control ticks, and their pooling over a cell's trials.

Counted ticks: from the grid's settle time on, before the first failed state (robot.failure's criterion of the cell).
Speed errors: achieved - commanded (v_x, v_y, omega_z) in the heading frame (data.metrics.heading_velocity),
mean and RMS. Drift: the cross-track error (m, + left) at the last counted tick, against the path the
command traces from the base pose at the first counted tick. Contact-pattern score: expert.evaluate's,
from foot heights (expert.observations), for each tick's commanded gait.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.batching import in_padded_batches
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.metrics import heading_velocity
from dynaflow_drake.expert.evaluate import GAIT_PAIRS, contact_pattern_score
from dynaflow_drake.expert.observations import CONTACT_HEIGHT, get_foot_kinematics
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.robot.failure import failure_limits

AXES = ("vx", "vy", "wz")
TRACKED_VX = 0.3  # m/s: a trial that survived "tracked" its command if its mean v_x error is within this


def counted_ticks(X: np.ndarray, cfg: Go1Config, criterion: str, settle_s: float) -> np.ndarray:
    """(T,) True at the ticks k >= settle_s / control_dt before the first failed state of X (T, 37)."""
    alive = ~np.logical_or.accumulate(S.failed(X, *failure_limits(cfg, criterion)))
    return alive & (np.arange(len(X)) >= round(settle_s / cfg.control_dt))


def speed_errors(X: np.ndarray, commands: np.ndarray, mask: np.ndarray) -> dict:
    """{axis}_mean_error, {axis}_rms_error and vx_achieved over the masked ticks; commands (T, 4) [gait, v_x, v_y, omega_z]."""
    v = heading_velocity(X[mask].astype(np.float64))
    err = v - commands[mask, 1:]
    out = {f"{a}_mean_error": float(err[:, i].mean()) for i, a in enumerate(AXES)}
    out.update({f"{a}_rms_error": float(np.sqrt(np.mean(err[:, i] ** 2))) for i, a in enumerate(AXES)})
    out["vx_achieved"] = float(v[:, 0].mean())
    return out


def cross_track_drift(X: np.ndarray, commands: np.ndarray, mask: np.ndarray, dt: float) -> float:
    """Signed cross-track error at the last masked tick e against the commanded path from the first masked tick s:
    p_ref(e) = p(s) + sum_k R(psi_ref(k)) [v_x, v_y](k) dt, psi_ref(k) = yaw(s) + sum_{j<k} omega_z(j) dt."""
    idx = np.flatnonzero(mask)
    s, e = idx[0], idx[-1]
    cmd = commands[s:e].astype(np.float64)
    psi = float(S.yaw(X[s].astype(np.float64))) + np.concatenate([[0.0], np.cumsum(cmd[:, 3]) * dt])
    c, sn = np.cos(psi[:-1]), np.sin(psi[:-1])
    step = np.stack([c * cmd[:, 1] - sn * cmd[:, 2], sn * cmd[:, 1] + c * cmd[:, 2]], axis=-1) * dt
    d = X[e, :2] - X[s, :2] - step.sum(axis=0)
    return float(-np.sin(psi[-1]) * d[0] + np.cos(psi[-1]) * d[1])


@functools.lru_cache(maxsize=2)
def _heights_fn(cfg: Go1Config):
    fk = get_foot_kinematics(cfg)
    return jax.jit(jax.vmap(lambda x: fk.heights(fk.positions(x))))


def foot_heights(cfg: Go1Config, X: np.ndarray) -> np.ndarray:
    """(T, 4) height of each foot's lowest point above the floor at the states X (T, 37)."""
    return in_padded_batches(_heights_fn(cfg), (np.asarray(X),), 256, dtype=jnp.float32)


def contact_score(heights: np.ndarray, commands: np.ndarray, mask: np.ndarray) -> float | None:
    """The contact-pattern score over the masked ticks, each judged against its commanded gait (None: no such tick)."""
    contacts, gaits = heights < CONTACT_HEIGHT, np.round(commands[:, 0]).astype(int)
    total = n = 0
    for g in GAIT_PAIRS:
        m = mask & (gaits == GAITS.index(g))
        if m.any():
            total, n = total + m.sum() * contact_pattern_score(contacts, g, m), n + m.sum()
    return float(total / n) if n else None


def trial_metrics(X: np.ndarray, commands: np.ndarray, cfg: Go1Config, criterion: str, settle_s: float) -> dict:
    """All metrics of one trial; X (T, 37) and commands (T, 4) at ticks 0 .. T-1. None where no tick counts."""
    mask = counted_ticks(X, cfg, criterion, settle_s)
    out = {"counted_ticks": int(mask.sum())}
    if not mask.any():
        return out | {f"{a}_{k}_error": None for a in AXES for k in ("mean", "rms")} | \
            {"vx_achieved": None, "drift": None, "contact_score": None}
    out.update(speed_errors(X, commands, mask))
    out["drift"] = cross_track_drift(X, commands, mask, cfg.control_dt)
    out["contact_score"] = contact_score(foot_heights(cfg, X), commands, mask)
    return out


def pool(trials: list[dict]) -> dict:
    """A cell's metrics over its trials, weighted by counted ticks (RMS pooled as RMS); tracked: the trials that
    survived within TRACKED_VX of the commanded v_x (standing up is not tracking a 2 m/s bound); drift: mean |drift|;
    mean_fall_time over the trials that fell; a chain's corridor counts and planned-vs-executed divergence."""
    ts = [t for t in trials if t["counted_ticks"]]
    n = sum(t["counted_ticks"] for t in ts)
    out = {"survived": sum(t["survived"] for t in trials), "trials": len(trials), "counted_ticks": n}
    out["tracked"] = sum(bool(t["survived"] and t["counted_ticks"] and abs(t["vx_mean_error"]) <= TRACKED_VX) for t in trials)
    out["survival_rate"] = out["survived"] / len(trials)
    falls = [t["fall_time"] for t in trials if not t["survived"] and t["fall_time"] is not None]
    out["mean_fall_time"] = sum(falls) / len(falls) if falls else None
    for key in [f"{a}_mean_error" for a in AXES] + ["vx_achieved", "contact_score"]:
        vals = [(t[key], t["counted_ticks"]) for t in ts if t[key] is not None]
        out[key] = sum(v * w for v, w in vals) / sum(w for _, w in vals) if vals else None
    for a in AXES:
        out[f"{a}_rms_error"] = math.sqrt(sum(t[f"{a}_rms_error"] ** 2 * t["counted_ticks"] for t in ts) / n) if n else None
    out["drift_abs"] = sum(abs(t["drift"]) for t in ts) / len(ts) if ts else None
    for key in ("corridor_passed", "corridor_reached", "corridor_inside", "planned_corridor_passed"):
        if any(key in t for t in trials):
            out[key] = sum(bool(t.get(key)) for t in trials)
    for key in ("corridor_max_lateral", "divergence_max_xy", "divergence_final_xy"):  # m: the seeds' mean and worst
        vals = [t[key] for t in trials if t.get(key) is not None]
        if vals:
            out[f"{key}_mean"], out[f"{key}_worst"] = sum(vals) / len(vals), max(vals)
    return out
