"""How well a dataset covers given states (e.g. the states a planner visits in closed loop).

Each state is described by what the planner sees of it, which is the same for every heading and floor position:
base height and the state part of the conditioning c (projected gravity, body linear and angular velocity, joint
positions and velocities). Features are scaled by the dataset's per-feature std; a query's distance is the RMS
per feature to its nearest dataset state (0: a state the data holds; 1: one std away in every feature).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from dynaflow_drake.data.conditioning import STATE_PART, conditioning
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S

PERCENTILES = (50, 90, 99)


def features(x: np.ndarray) -> np.ndarray:
    """(..., 34) base height and the state part of c, from states (..., 37)."""
    c = conditioning(x, np.zeros(x.shape[:-1], np.int32), np.zeros(x.shape[:-1] + (3,), x.dtype))
    return np.concatenate([x[..., 2:3], c[..., STATE_PART]], axis=-1)


def nearest_distances(data_states: np.ndarray, query_states: np.ndarray, sample: int = 50_000, seed: int = 0,
                      chunk: int = 512) -> np.ndarray:
    """(M,) normalized nearest-neighbour distance of each query state to `sample` random dataset states."""
    flat = data_states.reshape(-1, data_states.shape[-1])
    idx = np.random.default_rng(seed).choice(len(flat), min(sample, len(flat)), replace=False)
    ref = features(flat[idx].astype(np.float64))
    scale = np.maximum(ref.std(axis=0), 1e-6)
    ref = ref / scale
    ref_sq = (ref ** 2).sum(axis=1)
    q = features(np.asarray(query_states, np.float64)) / scale
    out = np.empty(len(q))
    for s in range(0, len(q), chunk):
        block = q[s:s + chunk]
        d2 = (block ** 2).sum(axis=1)[:, None] + ref_sq[None, :] - 2.0 * block @ ref.T
        out[s:s + chunk] = np.sqrt(np.maximum(d2.min(axis=1), 0.0) / ref.shape[1])
    return out


def coverage_report(data_states: np.ndarray, query_states: np.ndarray, **kw) -> dict:
    """Percentiles of the nearest distances, and the fraction of queries farther than 0.5 and 1 std."""
    d = nearest_distances(data_states, query_states, **kw)
    return {"queries": int(len(d)), **{f"p{p}": float(np.percentile(d, p)) for p in PERCENTILES},
            "beyond_0.5": float((d > 0.5).mean()), "beyond_1": float((d > 1.0).mean())}


def format_coverage(report: dict, source: str) -> str:
    """One line for `dynaflow data info --coverage`."""
    ps = " / ".join(f"{report[f'p{p}']:.3f}" for p in PERCENTILES)
    return (f"  coverage of {report['queries']} states from {source}: nearest-state distance (RMS std per feature) "
            f"p50/p90/p99 {ps}; {100 * report['beyond_0.5']:.1f} % beyond 0.5, {100 * report['beyond_1']:.1f} % beyond 1")


def read_states(path: Path) -> np.ndarray:
    """The `states` (M, 37) array of an .npz file, with a one-line error naming what is wrong."""
    try:
        with np.load(path, allow_pickle=False) as z:
            names = sorted(z.files)
            states = np.asarray(z["states"]) if "states" in names else None
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise UserInputError(f"{path}: not a readable .npz file ({type(e).__name__})") from None
    if states is None:
        raise UserInputError(f"{path}: expected an array 'states', got {names}")
    if states.ndim != 2 or states.shape[1] != S.STATE_DIM or not np.isfinite(states).all():
        raise UserInputError(f"{path}: states: expected finite values of shape (M, {S.STATE_DIM}), got {states.shape}")
    return states
