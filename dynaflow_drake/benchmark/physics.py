"""`dynaflow bench physics`: forward, gradient and batched throughput of Φ. Figures, never assertions."""

from __future__ import annotations

import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.machine import machine_info
from dynaflow_drake.physics.mjx_import import mjx
from dynaflow_drake.physics.mjx_rollout import get_physics
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot.config import GO1, Go1Config


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def bench_physics(cfg: Go1Config, horizon: int, batch_sizes: list[int], repeats: int, grad: bool, log=print,
                  mujoco_c: bool = True) -> dict:
    """Time Φ in MJX (jit, CPU/GPU as JAX picks), bare batched mjx.step and MuJoCo C; returns the figures as a dict.

    Bare MJX is horizon x substeps batched mjx.step calls in one loop (no action map, no state packing):
    Φ's batched rollout over the same number of physics steps is reported as a ratio of it."""
    rng = np.random.default_rng(0)
    x0 = keyframe_state(cfg)
    U = rng.uniform(-0.5, 0.5, (horizon, 12))
    phys = get_physics(cfg)
    result = {"horizon": horizon, "substeps": cfg.substeps, "timestep": cfg.timestep, "machine": machine_info()}

    single = jax.jit(phys.rollout)
    x0j, Uj = jnp.asarray(x0, jnp.float32), jnp.asarray(U, jnp.float32)
    t = time.perf_counter()
    single(x0j, Uj).block_until_ready()
    result["mjx_forward_compile_s"] = time.perf_counter() - t
    result["mjx_forward_ms"] = _median_ms(lambda: single(x0j, Uj).block_until_ready(), repeats)
    log(f"MJX forward: {result['mjx_forward_ms']:.2f} ms (compile {result['mjx_forward_compile_s']:.1f} s)")

    c = MujocoRollout(cfg)
    result["mujoco_c_forward_ms"] = _median_ms(lambda: c.rollout(x0, U), repeats)
    log(f"MuJoCo C forward: {result['mujoco_c_forward_ms']:.3f} ms")

    if grad:
        g = jax.jit(jax.grad(lambda U: _loss(phys, x0j, U)))
        t = time.perf_counter()
        g(Uj).block_until_ready()
        result["mjx_grad_compile_s"] = time.perf_counter() - t
        result["mjx_grad_ms"] = _median_ms(lambda: g(Uj).block_until_ready(), repeats)
        log(f"MJX gradient: {result['mjx_grad_ms']:.2f} ms (compile {result['mjx_grad_compile_s']:.1f} s)")

    batched = jax.jit(phys.rollout_batch)
    bare = jax.jit(lambda d: _bare_steps(phys, d, horizon * cfg.substeps))
    result["batched"] = []
    for b in batch_sizes:
        xb = jnp.tile(x0j, (b, 1))
        ub = jnp.asarray(rng.uniform(-0.5, 0.5, (b, horizon, 12)), jnp.float32)
        batched(xb, ub).block_until_ready()
        ms = _median_ms(lambda: batched(xb, ub).block_until_ready(), repeats)
        db = _batched_data(phys, xb)
        jax.block_until_ready(bare(db))
        bare_ms = _median_ms(lambda: jax.block_until_ready(bare(db)), repeats)
        c_ms = _median_ms(lambda: c.rollout(np.tile(x0, (b, 1)), np.asarray(ub, np.float64)), max(1, repeats // 2)) if mujoco_c else None
        row = {"batch": b, "mjx_ms": ms, "mjx_rollouts_per_s": 1e3 * b / ms, "bare_mjx_ms": bare_ms,
               "bare_mjx_rollouts_per_s": 1e3 * b / bare_ms, "phi_over_bare": ms / bare_ms,
               "mujoco_c_rollouts_per_s": None if c_ms is None else 1e3 * b / c_ms}
        result["batched"].append(row)
        log(f"batch {b}: Φ {row['mjx_rollouts_per_s']:.0f} rollouts/s, bare mjx.step {row['bare_mjx_rollouts_per_s']:.0f} "
            f"(Φ/bare {row['phi_over_bare']:.2f})")
    return result


def _batched_data(phys, xb):
    """A batch of mjx.Data at states xb holding the nominal-pose targets (what bare mjx.step starts from)."""
    return jax.vmap(lambda x: phys.data(x, jnp.zeros(12, x.dtype)))(xb)


def _bare_steps(phys, d, n: int):
    """n batched mjx.step calls in a loop, nothing else: the floor Φ's cost is compared with."""
    step = jax.vmap(lambda d: mjx.step(phys.model, d))
    with jax.default_matmul_precision("highest"):
        return jax.lax.fori_loop(0, n, lambda _, d: step(d), d)


def _loss(phys, x0, U):
    X = phys.rollout(x0, U)
    return jnp.sum(X[:, 2]) + jnp.sum(X[:, 19] ** 2)


def format_table(r: dict) -> str:
    """Human-readable table of bench_physics output."""
    m = r["machine"]
    lines = [
        f"Φ benchmark: H={r['horizon']} actions, {r['substeps']} x {r['timestep'] * 1e3:.0f} ms substeps",
        f"machine: {m['cpu']} ({m['cores']} cores), JAX {m['jax']} on {m['jax_backend']} {m['devices']}",
        f"{'quantity':<34}{'value':>14}",
        f"{'MJX forward, one rollout':<34}{r['mjx_forward_ms']:>11.2f} ms",
        f"{'MuJoCo C forward, one rollout':<34}{r['mujoco_c_forward_ms']:>11.3f} ms",
    ]
    if "mjx_grad_ms" in r:
        lines.append(f"{'MJX gradient, one rollout':<34}{r['mjx_grad_ms']:>11.2f} ms")
        lines.append(f"{'MJX gradient compile':<34}{r['mjx_grad_compile_s']:>12.1f} s")
    lines.append(f"{'MJX forward compile':<34}{r['mjx_forward_compile_s']:>12.1f} s")
    lines.append(f"{'batch':>8}{'Φ rollouts/s':>16}{'bare mjx.step':>16}{'Φ/bare':>9}{'MuJoCo C rollouts/s':>22}")
    for row in r["batched"]:
        c = "-" if row["mujoco_c_rollouts_per_s"] is None else f"{row['mujoco_c_rollouts_per_s']:.0f}"
        lines.append(f"{row['batch']:>8}{row['mjx_rollouts_per_s']:>16.0f}{row['bare_mjx_rollouts_per_s']:>16.0f}"
                     f"{row['phi_over_bare']:>9.2f}{c:>22}")
    return "\n".join(lines)


def run(args) -> int:
    r = bench_physics(GO1, args.horizon, args.batch_sizes, args.repeats, not args.no_grad, log=lambda *a: None,
                      mujoco_c=not args.no_mujoco_c)
    print(format_table(r))
    print(json.dumps(r))
    return 0
