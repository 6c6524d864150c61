"""Held-out sampling: plans from held-out windows, with the reference windows beside them."""

from __future__ import annotations

import io
from pathlib import Path

import jax
import numpy as np

from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.data.split import split_by_trajectory
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.io import write_bytes_atomic


def held_out_windows(dataset_path: Path, train_config, n: int, seed: int) -> dict:
    """n random held-out windows (numpy), from the split the checkpoint was trained with."""
    ds = load_dataset(dataset_path)
    _, held_idx = split_by_trajectory(ds, train_config.held_out_fraction, train_config.seed)
    arrays = batches.device_arrays(ds, held_idx, train_config.horizon)
    windows = batches.sample_windows(arrays, jax.random.PRNGKey(seed), n, train_config.horizon)
    return {k: np.asarray(v) for k, v in windows.items()}


def sample_held_out(checkpoint: Path, dataset_path: Path, n: int, flow_steps: int, seed: int, out: Path) -> dict:
    """Sample n plans (fixed noise seed) from held-out x0/c; write an .npz; return TRE statistics."""
    planner = load_planner(checkpoint, flow_steps=flow_steps, fixed_noise_seed=seed, batch=n)
    w = held_out_windows(dataset_path, planner.model.train_config, n, seed)
    states, actions = planner.plan_batch(w["x0"], w["cond"])
    tre = ((states - w["X1"]) ** 2).mean(axis=(1, 2))
    arrays = {"x0": w["x0"], "cond": w["cond"], "states": states, "reference": w["X1"]}
    if actions is not None:
        arrays["actions"] = actions
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(Path(out), buf.getvalue())
    return {"n": n, "flow_steps": flow_steps, "seed": seed, "tre_mean": float(tre.mean()), "tre_median": float(np.median(tre)), "out": str(out)}
