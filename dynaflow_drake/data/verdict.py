"""The verdict of `dynaflow data info`: feasible under Φ, infeasible, or a conventions mismatch, with the worst
one-step transitions of the replay (dynaflow_drake.data.feasibility)."""

from __future__ import annotations

import numpy as np

from dynaflow_drake.data.convert import UNKNOWN, source_controller
from dynaflow_drake.data.dataset import Dataset
from dynaflow_drake.data.feasibility import one_step_errors
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

ONE_STEP_TOLERANCE = 1e-2  # p99 of ||f(x_t, u_t) - x_t+1||; data made with Φ's step replay at ~1e-3 (docs/data.md)
WORST = 3  # transitions named


def dataset_verdict(ds: Dataset, cfg: Go1Config, feasibility: dict | None, traj_idx) -> dict:
    """{"verdict", "text", "worst"}: the replay's one-step p99 against ONE_STEP_TOLERANCE, explained by the source
    controller's settings (meta.source_controller, written by `data convert`) and the converter's warnings."""
    differs, unknown = _controller_differences(ds.meta, cfg) if ds.actions is not None else ([], [])
    warned = ds.meta.get("convention_warnings") or []
    doubts = differs + ([f"{len(warned)} convention warning(s) at conversion (meta.convention_warnings)"] if warned else [])
    if feasibility is None:
        why = "no actions: state-only data, which DynaFlow trains on" if ds.actions is None else "--replay 0"
        text = f"not replayed ({why})" + (f"; conventions mismatch: {', '.join(doubts)}" if doubts else "")
        return {"verdict": "conventions mismatch" if doubts else "not replayed", "text": text, "worst": []}
    worst = worst_transitions(ds, traj_idx, cfg)
    p99 = feasibility["one_step"]["p99"]
    named = "; worst transitions: " + ", ".join(
        f"trajectory {w['trajectory']} step {w['step']} ({w['error']:.2e}, most in {w['group']})" for w in worst)
    if p99 <= ONE_STEP_TOLERANCE:
        verdict, text = "feasible under Φ", f"feasible under Φ (one-step p99 {p99:.2e} <= {ONE_STEP_TOLERANCE:g})"
    elif doubts:
        verdict = "conventions mismatch"
        text = (f"conventions mismatch (one-step p99 {p99:.2e} > {ONE_STEP_TOLERANCE:g}): {', '.join(doubts)}; Φ replays "
                "the actions with this project's settings: train state-only, or convert actions made with this project's")
    else:
        verdict = "infeasible under Φ"
        text = f"infeasible under Φ (one-step p99 {p99:.2e} > {ONE_STEP_TOLERANCE:g})" + (
            f"; the source controller's {', '.join(unknown)} are unknown (data convert --controller)" if unknown else "")
    return {"verdict": verdict, "text": text + named, "worst": worst}


def worst_transitions(ds: Dataset, traj_idx, cfg: Go1Config, k: int = WORST) -> list[dict]:
    """The k largest one-step errors: trajectory, step t (x_t -> x_t+1), error and the state group it is largest in."""
    idx = np.asarray(traj_idx)
    residual = one_step_errors(ds, idx, cfg)
    error = np.linalg.norm(residual, axis=-1)
    out = []
    for flat in np.argsort(error, axis=None)[::-1][:k]:
        i, t = np.unravel_index(flat, error.shape)
        group = max(S.GROUPS, key=lambda g: float(np.abs(residual[i, t, S.GROUPS[g]]).max()))
        out.append({"trajectory": int(idx[i]), "step": int(t), "error": float(error[i, t]), "group": group})
    return out


def _controller_differences(meta: dict, cfg: Go1Config) -> tuple[list[str], list[str]]:
    """(settings that differ from cfg's, settings recorded as unknown); none for data without meta.source_controller
    (generated here, with this project's controller)."""
    theirs = meta.get("source_controller")
    if not theirs:
        return [], []
    ours = source_controller("project", cfg)
    unknown = [k for k in ours if theirs.get(k, UNKNOWN) == UNKNOWN]
    differs = [f"{k} {_short(theirs[k])} (this project's {_short(ours[k])})" for k in ours
               if k not in unknown and not np.allclose(theirs[k], ours[k])]
    return differs, unknown


def _short(value) -> str:
    if isinstance(value, list) and value == value[:3] * (len(value) // 3):
        return f"{value[:3]} per leg"
    return str(value)
