"""The controllers of the batched executor: per tick, the actions of B trials from the state they see.

Each is a `Controller`: its state before the first tick (host arrays), per-tick inputs (leading axis: ticks), the
device arguments it reads, a hashable `key` (what its compiled loop depends on) and `act(state, k, seen, command,
inputs_k, args) -> (state, u)`, traced into the executor's scan. `seen` (B, 37) float64 is the state the
controller sees, `command` (4,) float64 the tick's [gait, v_x, v_y, omega_z]. !DynaFlow runs the planner's own
sampling (FlowPlanner.sample_actions, one key per trial) through the receding-horizon core, conditioned on the
command plus control.command_feedback's correction when the controller has one; !Expert its policy's act; !HoldPose
the zero action.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.control import command_feedback as cf
from dynaflow_drake.control import receding_horizon as rh
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.expert.policy import load_expert
from dynaflow_drake.flow.planner import check_planner_robot, load_planner
from dynaflow_drake.io import resolve_checkpoint, resolve_path
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config


@dataclasses.dataclass
class Controller:
    key: tuple
    state: Any
    inputs: Any
    args: Any
    act: Callable


def make(controller, cfg: Go1Config, seeds: list[int], ticks: int) -> Controller:
    """The Controller of a scenario's `controller:` entry for trials with these random seeds."""
    if isinstance(controller, sc.DynaFlow):
        return _dynaflow(controller, cfg, seeds, ticks)
    if isinstance(controller, sc.Expert):
        return _expert(controller, cfg, seeds)
    return Controller(("hold", len(seeds)), (), (), (), _hold_act(len(seeds)))


@functools.lru_cache(maxsize=8)
def _hold_act(batch: int):
    return lambda state, k, seen, command, inputs, args: (state, jnp.zeros((batch, S.ACTION_DIM), jnp.float32))


@functools.lru_cache(maxsize=8)
def _planner(checkpoint: str, flow_steps: int, cfg: Go1Config, gains: tuple = ()):
    """The planner of a checkpoint, loaded once per setting (`gains`: PlannerConfig.gain_key)."""
    planner = load_planner(checkpoint, flow_steps=flow_steps, warm_up=False,
                           oscillation_gain={gait: {"front": f, "rear": r} for gait, (f, r) in gains})
    check_planner_robot(planner.cfg, planner.horizon, cfg, checkpoint)
    return planner


def _dynaflow(ctrl: sc.DynaFlow, cfg: Go1Config, seeds: list[int], ticks: int) -> Controller:
    checkpoint = str(resolve_checkpoint(ctrl.planner.checkpoint, "controller.planner.checkpoint"))
    gains = ctrl.planner.gain_key()
    planner = _planner(checkpoint, ctrl.planner.flow_steps, cfg, gains)
    apc, latency, fixed = ctrl.actions_per_plan, ctrl.latency_ticks, ctrl.planner.fixed_noise_seed
    rh.check_timing(planner.horizon, apc, latency, ctrl.ensemble_plans)
    plans = max(1, -(-ticks // apc))
    keys = np.array([[fixed if fixed is not None else rh.plan_key(s, j) for s in seeds] for j in range(plans)], np.uint32)
    key = ("dynaflow", checkpoint, ctrl.planner.flow_steps, apc, latency, len(seeds), ctrl.feedback_gains(), gains)
    state = (rh.initial(len(seeds), planner.horizon, ctrl.ensemble_plans, dtype=np.float32), cf.initial(len(seeds)))
    return Controller(key + (ctrl.ensemble_plans,), state, keys[np.arange(ticks) // apc], planner.params,
                      _dynaflow_act(cfg, *key[1:]))


@functools.lru_cache(maxsize=16)
def _dynaflow_act(cfg: Go1Config, checkpoint: str, flow_steps: int, apc: int, latency: int, batch: int,
                  feedback: cf.Gains | None, gains: tuple):
    """act(): the command feedback's correction updated from what the trials see; on ticks k % apc == 0 a plan from
    it (conditioning in float64, the planner's sampling in float32, trial b's noise from its key), submitted to the
    receding-horizon core; then the core's action (`gains`: the planner's oscillation gain, PlannerConfig.gain_key)."""
    planner = _planner(checkpoint, flow_steps, cfg, gains)

    def act(state, k, seen, command, key_row, params):
        plans, integral = state
        gait = jnp.full((batch,), jnp.round(command[0]).astype(jnp.int32))
        scheduled = jnp.tile(command[1:], (batch, 1))
        integral = cf.update(integral, gait, scheduled, seen, feedback, cfg.control_dt, jnp)

        def replan(p):
            c = conditioning(seen, gait, scheduled + integral, jnp).astype(jnp.float32)
            x0 = seen.astype(jnp.float32).at[:, :2].set(0.0)  # the planner plans from the origin, as FlowPlanner does
            with jax.enable_x64(False):
                actions, finite = planner.sample_actions(params, x0, c, key_row)
            return rh.submit(p, k, actions, finite, latency, jnp)  # a NaN/inf plan is not used

        plans = jax.lax.cond(k % apc == 0, replan, lambda p: p, plans)
        plans, u = rh.action(plans, k, jnp)
        return (plans, integral), u

    return act


@functools.lru_cache(maxsize=4)
def _policy(path: str, cfg: Go1Config):
    return load_expert(path, cfg)


def _expert(ctrl, cfg: Go1Config, seeds: list[int]) -> Controller:
    path = str(resolve_path(ctrl.policy, "controller.policy", "expert policy"))
    expert = _policy(path, cfg)
    carries = [expert.init_carry(jax.random.PRNGKey(s), 1) for s in seeds]
    state = jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *carries)
    return Controller(("expert", path, len(seeds)), state, (), (), _expert_act(cfg, path, len(seeds)))


@functools.lru_cache(maxsize=8)
def _expert_act(cfg: Go1Config, path: str, batch: int):
    """act(): the policy on what the trials see (float32, as ExpertPolicy feeds it), clipped to [-1, 1]."""
    expert = _policy(path, cfg)

    def act(carry, k, seen, command, inputs, args):
        gait = jnp.full((batch,), jnp.round(command[0]).astype(jnp.int32))
        with jax.enable_x64(False):
            carry, u = expert.act(carry, seen.astype(jnp.float32), jnp.tile(command[1:].astype(jnp.float32), (batch, 1)), gait)
        return carry, jnp.clip(u, -1.0, 1.0)

    return act
