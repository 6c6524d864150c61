"""The batched backend: all trials of one Monte Carlo cell stepped together in JAX/MJX.

It reproduces the Drake trial (station.build_diagram) tick by tick. At control tick k, in the order of
systems/planner_system.py: a pending plan takes effect at its tick; on ticks k % actions_per_plan == 0 the
flow model plans for every trial at once from x_k and c(x_k, command(t_k)), trial i's noise drawn from the
key plan_key(seed_i, k // actions_per_plan) (so each trial's noise equals its Drake run's); the action is
plan[k - plan start] (0 without a plan); then one vmapped MJX control step with the trial's pushes as a
world-frame force on the trunk CoM (xfrc_applied, as MujocoGo1Plant applies `applied_wrench`). Trials are
judged as systems/runner.py does: the run stops at the first progress chunk that ends in a failed state.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake import scenario as sc
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.montecarlo.spec import Config, Push, Spec
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.physics.mjx_rollout import jitted_step
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.station import command_segments, initial_state, realize_pushes
from dynaflow_drake.systems.command_source import command_at
from dynaflow_drake.systems.disturbances import PushDisturbance
from dynaflow_drake.systems.planner_system import plan_key
from dynaflow_drake.systems.runner import PROGRESS_STEPS

BACKEND = "batched"


@dataclasses.dataclass
class Rollout:
    """One cell's trials: states x_k (B, K+1, 37) and actions u_k (B, K, 12) for the K ticks simulated
    (the loop ends early once every trial has stopped), and each trial's outcome as the Drake path judges it."""

    states: np.ndarray
    actions: np.ndarray
    survived: np.ndarray
    fall_time: list
    base_height_min: np.ndarray
    distance: np.ndarray


def check_scenario(scenario: sc.Scenario) -> None:
    """Refuse what the batched backend does not model (the Drake backend does)."""
    obs = scenario.robot.observation
    if obs.latency_ticks or any(obs.noise_std.values()):
        raise UserInputError("robot.observation: the batched backend has no observation latency or noise; "
                             "use --backend drake")
    if isinstance(scenario.controller, sc.DynaFlow) and scenario.controller.max_latency_ms is not None:
        raise UserInputError("controller.max_latency_ms: a wall-clock deadline has no meaning for a batched plan; "
                             "use --backend drake")


def trial_scenario(scenario: sc.Scenario, config: Config, push: Push, seed: int) -> sc.Scenario:
    """The scenario of one trial, as the Drake runner builds it (montecarlo/runner.py _run_trial), validated."""
    pushes = [*scenario.disturbances, sc.Push(**dataclasses.asdict(push))]
    s = dataclasses.replace(scenario, random_seed=seed, disturbances=pushes)
    if config.checkpoint is not None:
        planner = dataclasses.replace(s.controller.planner, checkpoint=config.checkpoint, flow_steps=config.flow_steps)
        s.controller = dataclasses.replace(s.controller, planner=planner, replan_period=None,
                                           actions_per_plan=config.actions_per_plan)
    sc.validate(s, cfg=sc.robot_config(s))
    return s


@functools.lru_cache(maxsize=8)
def flow_sampler(checkpoint: str, flow_steps: int, cfg: Go1Config):
    """plan(x0 (B,37), c (B,39), keys (B,) ints) -> (actions (B,H,12), finite (B,)), compiled per batch size.

    The checkpoint's flow model sampled as FlowPlanner.plan_batch does (x0's base xy at the origin, float32),
    trial b's noise initial_noise(PRNGKey(keys[b]), 1): the per-trial planner's noise for the same key."""
    from dynaflow_drake.flow.checkpoint import load_checkpoint
    from dynaflow_drake.flow.planner import model_from_checkpoint
    from dynaflow_drake.flow.sampler import initial_noise, sample

    ckpt = load_checkpoint(Path(checkpoint))
    model = model_from_checkpoint(ckpt)
    same_robot = model_hash(dataclasses.replace(model.robot, keyframe=cfg.keyframe)) == model_hash(cfg)
    if not same_robot or model.horizon != cfg.horizon:
        raise UserInputError(f"{checkpoint}: the planner's robot model/conventions or horizon differ from robot.model")
    params = jax.device_put(ckpt.ema_params)

    @jax.jit
    def draw(params, x0, c, keys):
        z0 = jax.vmap(lambda k: initial_noise(model, jax.random.PRNGKey(k), 1)[0])(keys)
        states, actions = sample(model, params, x0, c, z0, flow_steps, final_rollout=False)
        finite = jnp.isfinite(actions).all(axis=(1, 2))
        return actions, finite if states is None else finite & jnp.isfinite(states).all(axis=(1, 2))

    def plan(x0, c, keys):
        x0 = np.asarray(x0, np.float32).copy()
        x0[:, :2] = 0.0
        keys = jnp.asarray(np.asarray(keys, np.uint32))
        actions, finite = draw(params, jnp.asarray(x0), jnp.asarray(c, jnp.float32), keys)
        return np.asarray(actions), np.asarray(finite)

    return plan


def push_forces(trials: list[sc.Scenario], control_dt: float, ticks: int) -> np.ndarray:
    """(B, ticks, 3) world force on the trunk at each tick, from the trials' PushDisturbance systems."""
    out = np.zeros((len(trials), ticks, 3))
    for b, s in enumerate(trials):
        system = PushDisturbance(realize_pushes(s), control_dt)
        context = system.CreateDefaultContext()
        for k in range(ticks):
            context.SetTime(k * control_dt)
            out[b, k] = system.get_output_port().Eval(context)[3:]
    return out


def stop_checks(duration: float, control_dt: float) -> dict[int, float]:
    """Tick index -> time of the progress chunk ends where systems/runner.py checks for a failure."""
    checks = {}
    for t in np.linspace(0.0, duration, PROGRESS_STEPS + 1)[1:]:
        checks.setdefault(math.ceil(t / control_dt - 1e-9), float(t))
    return checks


def rollout_cell(scenario: sc.Scenario, config: Config, pushes: list[Push], seeds: list[int],
                 progress: bool = False) -> Rollout:
    """Simulate one cell's trials (push i and planner seed i per trial) together and judge them."""
    from tqdm import tqdm

    check_scenario(scenario)
    trials = [trial_scenario(scenario, config, p, s) for p, s in zip(pushes, seeds)]
    cfg, ctrl = sc.robot_config(scenario), trials[0].controller
    dt, B, H = cfg.control_dt, len(trials), cfg.horizon
    ticks = math.ceil(scenario.duration / dt - 1e-9)
    force = push_forces(trials, dt, ticks)
    segments = command_segments(scenario)
    step = jitted_step(cfg)  # with the pushes as the trunk force
    plan = None if config.checkpoint is None else flow_sampler(config.checkpoint, config.flow_steps, cfg)
    latency = 0 if plan is None else ctrl.latency_ticks
    fixed = None if plan is None else ctrl.planner.fixed_noise_seed
    height, up_z = cfg.fail_height_push if scenario.failure == "push" else cfg.fail_height_tracking, cfg.fail_min_up_z
    checks = stop_checks(scenario.duration, dt) if scenario.stop_on_failure else {}

    x = np.tile(initial_state(scenario.robot, cfg), (B, 1)).astype(np.float32)
    X, U = np.empty((B, ticks + 1, S.STATE_DIM), np.float32), np.zeros((B, ticks, S.ACTION_DIM), np.float32)
    X[:, 0] = x
    active, start = np.zeros((B, H, S.ACTION_DIM), np.float32), np.full(B, -H)  # start -H: no plan, hold 0
    pending = {}  # tick a plan takes effect -> (actions, usable, tick it was requested)
    stop, t_end = np.full(B, ticks), np.full(B, scenario.duration)
    stopped = np.zeros(B, bool)
    for k in tqdm(range(ticks), desc=f"{config.method} {config.cell}", unit="tick", leave=False, disable=not progress):
        if plan is not None and k % ctrl.actions_per_plan == 0:
            command = command_at(segments, k * dt)
            c = conditioning(x.astype(np.float64), np.full(B, int(round(command[0]))), np.tile(command[1:], (B, 1)))
            keys = [fixed if fixed is not None else plan_key(s, k // ctrl.actions_per_plan) for s in seeds]
            pending[k + latency] = (*plan(x, c, keys), k)
        if k in pending:  # a plan with a NaN/inf is not used: that trial keeps its last plan
            actions, usable, requested = pending.pop(k)
            active[usable], start[usable] = actions[usable], requested
        i = k - start
        U[:, k] = np.where((i < H)[:, None], active[np.arange(B), np.minimum(i, H - 1)], 0.0)
        x = X[:, k + 1] = np.asarray(step(x, U[:, k], force[:, k].astype(np.float32)))
        if k + 1 in checks:
            new = ~stopped & S.failed(x, height, up_z)
            stop[new], t_end[new] = k + 1, checks[k + 1]
            stopped |= new
            if stopped.all():
                break
    X, U = X[:, : k + 2], U[:, : k + 1]
    failed = S.failed(X, height, up_z)
    survived = np.array([not failed[b, : stop[b] + 1].any() for b in range(B)])
    fall = [None if survived[b] else min(int(np.argmax(failed[b])) * dt, float(t_end[b])) for b in range(B)]
    hmin = np.array([X[b, : stop[b] + 1, 2].min() for b in range(B)], dtype=float)
    last = np.minimum(stop, X.shape[1] - 1)
    distance = (X[np.arange(B), last, 0] - X[:, 0, 0]).astype(float)  # along +x: the start heading of the keyframe
    return Rollout(X, U, survived, fall, hmin, distance)


def run_cell(scenario: sc.Scenario, config: Config, spec: Spec, trials: list[int],
             progress: bool = False) -> list[dict]:
    """results.jsonl records of the given trials of one cell (wall_s: the cell's wall time per trial)."""
    t0 = time.perf_counter()
    pushes, seeds = [spec.draw_push(i) for i in trials], [spec.trial_seed(i) for i in trials]
    r = rollout_cell(scenario, config, pushes, seeds, progress)
    wall = (time.perf_counter() - t0) / len(trials)
    return [{"method": config.method, "cell": config.cell, "trial": i, "config": dataclasses.asdict(config),
             "seed": seed, "push": dataclasses.asdict(push), "survived": bool(r.survived[b]),
             "fall_time": r.fall_time[b], "base_height_min": float(r.base_height_min[b]), "distance": float(r.distance[b]), "wall_s": wall,
             "backend": BACKEND}
            for b, (i, push, seed) in enumerate(zip(trials, pushes, seeds))]
