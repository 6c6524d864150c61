"""`dynaflow bench train` and `dynaflow bench plan`: figures with the machine they ran on."""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import time
import types

import jax
import numpy as np

from dynaflow_drake.data.conditioning import COND_DIM
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.dit import count_params
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.flow.train import Trainer, peak_device_bytes
from dynaflow_drake.machine import machine_info
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot.config import GO1

PAPER_WINDOWS = 25_000 * 1024  # the paper's training budget: 25k steps at batch 1024


def _synthetic_arrays(cfg, n: int = 8, T: int = 64) -> dict:
    """Trajectories of smoothed random actions from the home pose (only for timing)."""
    rng = np.random.default_rng(0)
    home = keyframe_state(cfg)
    U = np.clip(np.cumsum(rng.normal(0, 0.1, (n, T, 12)), axis=1), -1, 1)
    roll = MujocoRollout(cfg)
    X = np.stack([np.concatenate([home[None], roll.rollout(home, u)[:-1]]) for u in U])
    ds = types.SimpleNamespace(states=X.astype(np.float32), actions=U.astype(np.float32),
                               commands=np.zeros((n, T, 3), np.float32), gait=np.zeros((n, T), np.int32))
    return batches.device_arrays(ds, np.arange(n), cfg.horizon)


def bench_train(config_spec: str, method: str, batch_size: int | None, steps: int, lock: str | None = None) -> dict:
    """Step time, windows/s, compile time and peak device memory of the compiled training step on all local devices,
    and the minutes the paper's 25.6 M windows would take at that rate (compile included); batch_size None: the config's.
    cpu_ms_per_step is this process's CPU time (all threads) per step: on a shared machine it moves less than the wall time."""
    config = TrainConfig.load(config_spec)
    config = dataclasses.replace(config, method=method, batch_size=batch_size or config.batch_size)
    trainer = Trainer.create(config, _synthetic_arrays(GO1))
    update = trainer.compiled_step()
    key = jax.random.PRNGKey(0)
    t = time.perf_counter()
    trainer.state, m = update(trainer.state, trainer.arrays, key)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t
    with _exclusive(lock):
        t, cpu = time.perf_counter(), time.process_time()
        for i in range(steps):
            trainer.state, m = update(trainer.state, trainer.arrays, jax.random.fold_in(key, i))
        jax.block_until_ready(m)
        dt, cpu_dt = (time.perf_counter() - t) / steps, (time.process_time() - cpu) / steps
    windows_per_s = config.batch_size / dt
    return {"config": config_spec, "method": method, "batch_size": config.batch_size,
            "network_dtype": config.network_dtype, "phi_unroll": config.phi_unroll,
            "param_count": count_params(trainer.state["params"]), "devices": jax.device_count(),
            "step_ms": 1e3 * dt, "cpu_ms_per_step": 1e3 * cpu_dt, "steps_per_s": 1 / dt, "windows_per_s": windows_per_s, "compile_s": compile_s,
            "peak_device_bytes": peak_device_bytes(),
            "minutes_per_paper_budget": (PAPER_WINDOWS / windows_per_s + compile_s) / 60,
            "machine": machine_info()}


@contextlib.contextmanager
def _exclusive(lock: str | None):
    """Hold an exclusive lock on the file `lock` (None: no lock), so benches that compile in parallel time alone."""
    if lock is None:
        yield
        return
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def bench_plan(checkpoint, flow_steps: int, repeats: int) -> dict:
    """Latency of one replan (plan() of a batch-1 planner, numpy in/out), p50/p95."""
    t = time.perf_counter()
    planner = load_planner(checkpoint, flow_steps=flow_steps)
    build_s = time.perf_counter() - t
    x0, c = keyframe_state(planner.cfg), np.zeros(COND_DIM)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        planner.plan(x0, c)
        times.append(1e3 * (time.perf_counter() - t))
    return {"checkpoint": str(checkpoint), "flow_steps": flow_steps, "method": planner.method,
            "latency_ms_p50": float(np.percentile(times, 50)), "latency_ms_p95": float(np.percentile(times, 95)),
            "build_s": build_s, "machine": machine_info()}
