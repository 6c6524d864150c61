"""Statewise Admissibility Error (SAE, DDAT / DynaFlow paper) under Φ's one-step dynamics f.

For a transition x_i -> x_{i+1}: ID(x_i, x_{i+1}) = argmin_{u in [-1, 1]^12} |x_{i+1} - f(x_i, u)|^2 and
SAE = |x_{i+1} - f(x_i, ID)| (raw 37-d Euclidean norm). The inverse dynamics are solved by projected
Levenberg-Marquardt on the residual r(u) = W (f(x, u) - x_{i+1}), batched with jax.vmap over
MjxPhysics.step: J = dr/du (37 x 12, forward mode), u <- clip(u - (J'J + lam I)^-1 J'r), the step kept
if it lowers |r| (lam / 3) and dropped otherwise (lam * 4); coordinates at a bound whose gradient
points outward are frozen for the step (their columns of J zeroed). Two stages share the budget of
`iterations` steps: the first weighs velocities by control_dt (W: the position change they make in
one step, where the jumps below are smaller) and ends after half the budget or at a proposed step
below 100 `tol` (max norm over u); the second, from its result, solves the SAE objective itself
(W = I) and ends at a step below `tol`.

The one-step map of the Go1 model is discontinuous in u where a foot contact switches on or off
within the step (a joint velocity jumps by several rad/s across a tiny change of u, in MuJoCo C as
in MJX), so a local method can stall at a jump. Each transition is therefore solved from
1 + `restarts` starts — the warm start (the action whose joint targets are x_{i+1}'s joint angles)
and the `restarts` best of `candidates` uniform random actions (numpy seed `seed`), screened by
their one-step residual in MuJoCo C — and the best result is kept. `solver_settings` records these
choices.

Measured (float32, defaults, 2 CPU cores) on the 48 feasible transitions of tests/test_eval_sae.py
(MuJoCo C rollouts of smooth random actions; MJX vs the float64 data at the true action: median
7e-5, max 2.5e-4): residual median 4e-5 and 46 of 48 below 1e-4. The other 2 stall at 0.012 and
0.026, each with a foot at the edge of contact (one lifts off within the step; the other stays in at
0.1 mm, so nearby actions lift it); 3 more restarts leave 1, at 0.019.
With f evaluated again at the solution by another compiled program (report.admissibility), float32
rounding makes the median 8e-5, and a solution at the edge of a jump can land on its other side.
float64 (jax x64) reaches 1e-9. With the perturbed targets of that test as well: median 35 steps of
the 60, 3 % at the budget; 13-19 ms per row after a one-minute compile.

On CPU the derivatives of MJX's Cholesky solves go through jaxlib's batched LAPACK kernels (scipy's
OpenBLAS). A kernel over a large batch splits it over XLA's thread pool and can deadlock when two run
at once on a small machine, and OpenBLAS's own threads slow the tiny solves down by up to 50x when
the cores are shared: the solver runs `SUB_BATCH` rows at a time (jax.lax.map) with OpenBLAS on one
thread.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.batching import SUB_BATCH, in_padded_batches, one_blas_thread
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.mjx_rollout import get_physics, jitted_step
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

ITERATIONS = 60
TOL = 1e-5
DAMPING = 1e-2
RESTARTS = 3
CANDIDATES = 256
SEED = 0
BATCH = 128


def solver_settings(iterations: int = ITERATIONS, tol: float = TOL, damping: float = DAMPING, precision: str = "float32",
                    restarts: int = RESTARTS, seed: int = SEED, candidates: int = CANDIDATES) -> dict:
    """The inverse-dynamics solver settings, for recording beside SAE figures."""
    return {"method": "projected Levenberg-Marquardt on W (f(x, u) - x_next), u in [-1, 1]^12: J by forward mode, "
                      "u <- clip(u - (J'J + lam I)^-1 J'r), step kept iff |r| drops (lam / 3, else lam * 4), bound-pinned "
                      "coordinates frozen; stage 1 W = diag(1 on qpos, control_dt on qvel) until a step below 100 tol "
                      "(max norm) or iterations / 2, stage 2 W = I until a step below tol or the budget; best of a warm "
                      "start (targets = x_next's joints) and the `restarts` best of `candidates` random actions",
            "iterations": iterations, "tol": tol, "damping": damping, "precision": precision, "restarts": restarts,
            "seed": seed, "candidates": candidates, "norm": "L2 over the raw 37-d state"}


@functools.lru_cache(maxsize=8)
def _solver(cfg: Go1Config, precision: str, iterations: int, tol: float, damping: float):
    phys = get_physics(cfg, precision)
    lower = jnp.asarray(np.clip(cfg.target_to_action(cfg.joint_lower), -1.0, 1.0), phys.dtype)
    upper = jnp.asarray(np.clip(cfg.target_to_action(cfg.joint_upper), -1.0, 1.0), phys.dtype)
    eye = jnp.eye(len(lower), dtype=phys.dtype)
    w_first = jnp.asarray(np.r_[np.ones(S.NQ), np.full(S.NV, cfg.control_dt)], phys.dtype)

    def linearize(u, x, x_next):
        """f(x, u) - x_next and its Jacobian in u."""
        def r(v):
            res = phys.step(x, v) - x_next
            return res, res

        J, res = jax.jacfwd(r, has_aux=True)(u)
        return res, J

    def solve(x, x_next, u0):
        def cond(c):
            return (c[0] < iterations) & (c[1] < 2)

        def body(c):
            i, stage, u, r, J, lam = c
            first = stage == 0
            w = jnp.where(first, w_first, 1.0)
            Jw, rw = w[:, None] * J, w * r
            g = Jw.T @ rw
            pinned = ((u <= lower) & (g > 0)) | ((u >= upper) & (g < 0))
            Jw = jnp.where(pinned, 0.0, Jw)
            u_try = jnp.clip(u - jnp.linalg.solve(Jw.T @ Jw + lam * eye, Jw.T @ rw), lower, upper)
            r_try, J_try = linearize(u_try, x, x_next)
            better = jnp.sum((w * r_try) ** 2) < jnp.sum(rw ** 2)
            keep = lambda new, old: jnp.where(better, new, old)
            ends = (jnp.max(jnp.abs(u_try - u)) < jnp.where(first, 100 * tol, tol)) | (first & (i + 1 >= iterations // 2))
            lam = jnp.where(ends, damping, jnp.where(better, lam / 3, lam * 4))
            return i + 1, stage + ends, keep(u_try, u), keep(r_try, r), keep(J_try, J), lam

        r0, J0 = linearize(u0, x, x_next)
        init = (jnp.asarray(0), jnp.asarray(0), u0, r0, J0, jnp.asarray(damping, phys.dtype))
        u = jax.lax.while_loop(cond, body, init)[2]
        return u, jnp.linalg.norm(phys.step(x, u) - x_next)

    def run(x, x_next, u0):
        return jax.lax.map(lambda a: solve(*a), (x, x_next, u0), batch_size=SUB_BATCH)  # vmapped within each sub-batch

    return jax.jit(run), phys.dtype, (np.asarray(lower), np.asarray(upper))


def solve_inverse_dynamics(cfg: Go1Config, x, x_next, iterations: int = ITERATIONS, tol: float = TOL,
                           damping: float = DAMPING, precision: str = "float32", batch: int = BATCH,
                           restarts: int = RESTARTS, seed: int = SEED, candidates: int = CANDIDATES, progress: bool = False):
    """Best one-step actions u (B, 12) and residuals |x_next - f(x, u)| (B,) for transitions x, x_next (B, 37) or (37,).

    The B * (1 + restarts) problems are solved in chunks of `batch` rows (rounded up to a multiple of
    SUB_BATCH; on a CPU always SUB_BATCH; the last chunk padded), so any B compiles one shape. The box is intersected with the
    actions whose targets stay within the joint limits (the dynamics are the same beyond, since
    targets are clipped there).
    """
    x, x_next = np.asarray(x), np.asarray(x_next)
    single = x.ndim == 1
    x, x_next = np.atleast_2d(x), np.atleast_2d(x_next)
    S.check_state(x, "x", batch=True)
    S.check_state(x_next, "x_next", batch=True)
    if x.shape != x_next.shape:
        raise UserInputError(f"x_next: expected shape {x.shape} like x, got {x_next.shape}")
    if iterations < 1 or tol < 0 or damping <= 0 or batch < 1 or restarts < 0:
        raise UserInputError(f"inverse dynamics settings: expected iterations >= 1, tol >= 0, damping > 0, batch >= 1, "
                             f"restarts >= 0; got {iterations}, {tol}, {damping}, {batch}, {restarts}")
    run, dtype, (lower, upper) = _solver(cfg, precision, iterations, tol, damping)
    n = x.shape[0]
    warm = np.clip(cfg.target_to_action(x_next[:, S.JOINT_POS]), lower, upper)
    starts = np.concatenate([warm[None], _screened_starts(cfg, x, x_next, restarts, candidates, seed, lower, upper)])
    starts = starts.reshape(-1, len(lower))
    xs_all, xn_all = np.tile(x, (restarts + 1, 1)), np.tile(x_next, (restarts + 1, 1))
    with one_blas_thread():
        u, r = in_padded_batches(run, (xs_all, xn_all, starts), _chunk_rows(batch, starts.shape[0]), progress,
                                 "inverse dynamics", dtype)
    u, r = u.reshape(restarts + 1, n, -1), r.reshape(restarts + 1, n)
    best = np.argmin(r, axis=0)
    u, r = u[best, np.arange(n)], r[best, np.arange(n)]
    return (u[0], r[0]) if single else (u, r)


def _chunk_rows(batch: int, rows: int) -> int:
    """Rows per compiled call: on a CPU always SUB_BATCH (the rows run SUB_BATCH at a time anyway, and every caller
    then shares one compiled shape); on an accelerator `batch`, at most `rows`, rounded up to a multiple of SUB_BATCH."""
    if jax.default_backend() == "cpu":
        return SUB_BATCH
    return -(-min(batch, rows) // SUB_BATCH) * SUB_BATCH


def reached_states(cfg: Go1Config, x, u, precision: str = "float32", batch: int = BATCH) -> np.ndarray:
    """f(x, u) (B, 37) for x (B, 37), u (B, 12), in the solver's chunks (one compiled shape beside the solver's)."""
    x, u = np.asarray(x), np.asarray(u)
    step = jitted_step(cfg, precision)
    return in_padded_batches(step, (x, u), _chunk_rows(batch, x.shape[0]), dtype=get_physics(cfg, precision).dtype)


def _screened_starts(cfg: Go1Config, x, x_next, k: int, candidates: int, seed: int, lower, upper) -> np.ndarray:
    """(k, B, 12): per transition, the k of `candidates` uniform random actions with the smallest one-step residual (MuJoCo C)."""
    n = x.shape[0]
    if k == 0:
        return np.empty((0, n, len(lower)))
    cand = np.random.default_rng(seed).uniform(lower, upper, (n, max(candidates, k), len(lower)))
    sim = MujocoRollout(cfg)
    res = np.array([[np.sum((sim.step(x[i], u) - x_next[i]) ** 2) for u in cand[i]] for i in range(n)])
    best = np.argsort(res, axis=1)[:, :k]
    return np.transpose(cand[np.arange(n)[:, None], best], (1, 0, 2))


def sae(cfg: Go1Config, states, **solver_kwargs) -> np.ndarray:
    """Per-transition SAE of state trajectories (T, 37) -> (T-1,) or (N, T, 37) -> (N, T-1)."""
    states = np.asarray(states)
    if states.ndim not in (2, 3) or states.shape[-1] != S.STATE_DIM or states.shape[-2] < 2:
        raise UserInputError(f"states: expected shape (T, 37) or (N, T, 37) with T >= 2, got {states.shape}")
    lead = states.shape[:-2]
    x = states[..., :-1, :].reshape(-1, S.STATE_DIM)
    x_next = states[..., 1:, :].reshape(-1, S.STATE_DIM)
    _, r = solve_inverse_dynamics(cfg, x, x_next, **solver_kwargs)
    return r.reshape(*lead, states.shape[-2] - 1)
