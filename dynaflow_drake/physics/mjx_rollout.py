"""Φ in MJX: rollout(x0, U) -> X as a pure JAX function (jit-, vmap- and grad-able).

Semantics (identical to MujocoRollout): from x0 = qpos||qvel with every other MjData field at
its default, each action u_i is mapped to joint targets (Go1Config.action_to_target) and held
for cfg.substeps physics steps; X[i] is the state after action i. Warm start is disabled in
the model, so the state is Markov. Matmuls run at the highest precision inside Φ (TF32 would
otherwise be used on GPUs). float64 needs jax_enable_x64 on before the first JAX call.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from dynaflow_drake.physics.mjx_import import mjx

from dynaflow_drake.jax_setup import enable_compilation_cache
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import body_id, load_model
from dynaflow_drake.robot import friction_compensation
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

PRECISIONS = ("float32", "float64")


def _check_precision(precision: str):
    if precision not in PRECISIONS:
        raise UserInputError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    x64 = jax.config.read("jax_enable_x64")
    if precision == "float64" and not x64:
        raise UserInputError("precision='float64' needs jax_enable_x64=True (set JAX_ENABLE_X64=1 before importing JAX)")
    if precision == "float32" and x64:
        raise UserInputError("precision='float32' with jax_enable_x64=True is not supported: pick float64 or turn x64 off")
    return jnp.float64 if precision == "float64" else jnp.float32


class MjxPhysics:
    """The Go1 model on device plus the one-step and rollout functions of Φ."""

    def __init__(self, cfg: Go1Config, precision: str = "float32"):
        enable_compilation_cache()
        self.cfg = cfg
        self.precision = precision
        self.dtype = _check_precision(precision)
        self.mj_model = load_model(cfg)
        with jax.ensure_compile_time_eval():  # concrete arrays even if first built inside a jit trace
            self.model = mjx.put_model(self.mj_model, impl="jax")
            self._data0 = mjx.make_data(self.model)

    def data(self, x, u):
        """mjx.Data at state x (37,) holding the joint targets of action u (12,); every other field at its default."""
        return self._data0.replace(qpos=x[: S.NQ], qvel=x[S.NQ :], ctrl=self.cfg.action_to_target(u, xp=jnp))

    def step(self, x, u, trunk_wrench=None, model=None, compensation=None):
        """One control step: x (37,), u (12,) -> next state (37,).

        trunk_wrench (6,), optional: a world-frame wrench [torque; force] (Drake's order) on the trunk's centre of
        mass held over the step (xfrc_applied, the field MujocoGo1Plant's applied_wrench input sets); None leaves
        the graph as Φ's. model, optional: an mjx.Model of the same structure to step instead of self.model (e.g.
        with disturbed parameters). compensation, optional: a robot.friction_compensation.Compensation whose
        feed-forward torque (from the step's first state) the motors add to their PD torque, carried as a shift of
        the position target by tau_ff / kp (so the motor's torque limit still applies; at a joint limit the model's
        control range clamps the shift)."""
        with jax.default_matmul_precision("highest"):
            d = self.data(x, u)
            if compensation is not None:
                tau = friction_compensation.torque(compensation, d.ctrl, x[S.JOINT_POS], jnp)
                d = d.replace(ctrl=d.ctrl + tau / self.cfg.kp)
            if trunk_wrench is not None:
                w = jnp.concatenate([trunk_wrench[3:], trunk_wrench[:3]])  # MuJoCo's order: [force; torque]
                d = d.replace(xfrc_applied=d.xfrc_applied.at[body_id(self.mj_model, "trunk")].set(w))
            d = _substeps(self.model if model is None else model, d, self.cfg.substeps)
            return jnp.concatenate([d.qpos, d.qvel])

    def rollout(self, x0, U, unroll: int = 1):
        """Φ(x0, U): x0 (37,), U (H, 12) -> X (H, 37), the states after each action.

        unroll: control steps per iteration of the scan over the horizon (same result; fewer loop
        iterations trade compile time for step latency on a GPU)."""
        S.check_state(x0, "x0", batch=False)
        if U.ndim != 2 or U.shape[-1] != S.ACTION_DIM:
            raise UserInputError(f"U: expected shape (H, 12), got {tuple(U.shape)}")
        x0 = jnp.asarray(x0, self.dtype)
        U = jnp.asarray(U, self.dtype)

        def body(x, u):
            x = self.step(x, u)
            return x, x

        _, X = jax.lax.scan(body, x0, U, unroll=unroll)
        return X

    def rollout_batch(self, x0, U, unroll: int = 1):
        """Batched Φ: x0 (B, 37), U (B, H, 12) -> X (B, H, 37)."""
        S.check_state(x0, "x0", batch=True)
        if U.ndim != 3 or U.shape[0] != x0.shape[0] or U.shape[-1] != S.ACTION_DIM:
            raise UserInputError(f"U: expected shape ({x0.shape[0]}, H, 12), got {tuple(U.shape)}")
        return jax.vmap(lambda x, u: self.rollout(x, u, unroll))(x0, U)


def _substeps(model, d, n: int):
    """n physics steps; unrolled, since n is small and a scan adds a sequential loop per step."""
    for _ in range(n):
        d = mjx.step(model, d)
    return d


@functools.lru_cache(maxsize=4)
def get_physics(cfg: Go1Config, precision: str = "float32") -> MjxPhysics:
    """Shared MjxPhysics per (config, precision), so compiled functions are reused."""
    return MjxPhysics(cfg, precision)


@functools.lru_cache(maxsize=8)
def jitted_step(cfg: Go1Config, precision: str = "float32"):
    """A jitted batched f (Φ's one control step), shared across callers: x (B, 37), u (B, 12)[, trunk_wrench (B, 6)] -> (B, 37)."""
    return jax.jit(jax.vmap(get_physics(cfg, precision).step))


@functools.lru_cache(maxsize=8)
def jitted_rollout(cfg: Go1Config, precision: str = "float32", batched: bool = True):
    """A jitted Φ (batched or single), shared across callers."""
    phys = get_physics(cfg, precision)
    return jax.jit(phys.rollout_batch if batched else phys.rollout)
