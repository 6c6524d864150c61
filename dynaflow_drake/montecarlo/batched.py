"""The batched backend: all trials of one Monte Carlo cell stepped together in JAX/MJX.

It reproduces the Drake trial (station.build_diagram) tick by tick, with the receding-horizon core that
systems/planner_system.py runs (control.receding_horizon): on its planning ticks the flow model plans for
every trial at once from x_k and c(x_k, command(t_k)), trial i's noise drawn from the key
plan_key(seed_i, k // actions_per_plan) (so each trial's noise equals its Drake run's); the core gives each
trial's action; then one vmapped MJX control step with the trial's pushes as a world-frame force on the trunk
CoM (xfrc_applied, as MujocoGo1Plant applies `applied_wrench`). Trials are judged as systems/runner.py does
(robot.failure's criterion): the run stops at the first progress chunk that ends in a failed state.

The other disturbances run the Drake diagram's definitions (systems.disturbances, realized per trial by
station.realize_disturbances): the planner sees the DelayLine's output with EstimateNoise's noise, the plant
gets the CommandLink's output, and trials with plant parameters step MJX models whose changed fields
(apply_plant_params' edits, read from each trial's edited MuJoCo model) are vmapped per trial.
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
from tqdm import tqdm

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.control.receding_horizon import RecedingHorizon
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.montecarlo.runner import make_record, trial_extra, trial_scenario
from dynaflow_drake.montecarlo.spec import Config, Point, Spec
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.physics.mjx_rollout import get_physics, jitted_step
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.robot.failure import failure_limits
from dynaflow_drake.composition.station import Disturbances, command_segments, initial_state, realize_disturbances
from dynaflow_drake.systems import disturbances as dist
from dynaflow_drake.systems.command_source import command_at
from dynaflow_drake.systems.disturbances import PushDisturbance, PushSpec
from dynaflow_drake.systems.planner_system import plan_key
from dynaflow_drake.composition.runner import PROGRESS_STEPS
from dynaflow_drake.flow.checkpoint import load_checkpoint
from dynaflow_drake.flow.planner import check_planner_robot, model_from_checkpoint
from dynaflow_drake.flow.sampler import initial_noise, sample
from dynaflow_drake.physics.mjx_import import mjx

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
    failure: list  # per trial: None, or why it failed (a fall, or "physics diverged at t = ...")


def check_scenario(scenario: sc.Scenario) -> None:
    """Refuse what the batched backend does not model (the Drake backend does)."""
    obs = scenario.robot.observation
    if obs.latency_ticks or any(obs.noise_std.values()):
        raise UserInputError("robot.observation: the batched backend has no observation latency or noise; "
                             "use --backend drake")
    if isinstance(scenario.controller, sc.DynaFlow) and scenario.controller.max_latency_ms is not None:
        raise UserInputError("controller.max_latency_ms: a wall-clock deadline has no meaning for a batched plan; "
                             "use --backend drake")


@functools.lru_cache(maxsize=8)
def flow_sampler(checkpoint: str, flow_steps: int, cfg: Go1Config):
    """plan(x0 (B,37), c (B,39), keys (B,) ints) -> (actions (B,H,12), finite (B,)), compiled per batch size.

    The checkpoint's flow model sampled as FlowPlanner.plan_batch does (x0's base xy at the origin, float32),
    trial b's noise initial_noise(PRNGKey(keys[b]), 1): the per-trial planner's noise for the same key."""
    ckpt = load_checkpoint(Path(checkpoint))
    model = model_from_checkpoint(ckpt)
    check_planner_robot(model.robot, model.horizon, cfg, checkpoint)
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


def push_forces(realized: list[Disturbances], control_dt: float, ticks: int) -> np.ndarray:
    """(B, ticks, 3) world force on the trunk at each tick, from the trials' PushDisturbance systems."""
    out = np.zeros((len(realized), ticks, 3))
    for b, r in enumerate(realized):
        system = PushDisturbance(r.pushes, control_dt)
        context = system.CreateDefaultContext()
        for k in range(ticks):
            context.SetTime(k * control_dt)
            out[b, k] = system.get_output_port().Eval(context)[3:]
    return out


_PROBE = dist.PlantParams(np.full(12, 0.9), np.full(12, 0.9), 1.0, np.full(3, 0.01), 0.5, 5.0, 30.0)


def _leaf_value(m, path: str) -> np.ndarray:
    for name in path.strip(".").split("."):
        m = getattr(m, name)
    return np.asarray(m)


@functools.lru_cache(maxsize=2)
def _varying_leaves(cfg: Go1Config) -> tuple[tuple[int, str], ...]:
    """(leaf index, key path) of the mjx.Model leaves that apply_plant_params changes, found by making every
    change once; each leaf must equal the edited MuJoCo model's field of that name (checked here)."""
    edited = dist.apply_plant_params(load_model(cfg), _PROBE)
    base = jax.tree_util.tree_flatten_with_path(get_physics(cfg).model)[0]
    put = jax.tree_util.tree_leaves(mjx.put_model(edited, impl="jax"))
    out = []
    for i, ((path, a), b) in enumerate(zip(base, put)):
        if not np.array_equal(np.asarray(a), np.asarray(b)):
            name = jax.tree_util.keystr(path)
            if not np.array_equal(np.asarray(b), _leaf_value(edited, name).astype(np.asarray(b).dtype)):
                raise RuntimeError(f"mjx.Model leaf {name} is not the MuJoCo model's field of that name")
            out.append((i, name))
    return tuple(out)


@functools.lru_cache(maxsize=2)
def _model_step(cfg: Go1Config):
    """A jitted batched step f(x (B,37), u (B,12), force (B,3), varying) where varying holds each trial's values
    of the _varying_leaves (B, ...), in that order."""
    phys = get_physics(cfg)
    leaves, treedef = jax.tree_util.tree_flatten(phys.model)
    index = [i for i, _ in _varying_leaves(cfg)]

    def one(x, u, f, varying):
        model = list(leaves)
        for i, v in zip(index, varying):
            model[i] = v
        return phys.step(x, u, f, jax.tree_util.tree_unflatten(treedef, model))

    return jax.jit(jax.vmap(one))


def plant_step(cfg: Go1Config, realized: list[Disturbances]):
    """step(x, u, force) for the trials: jitted_step unless some trial's plant parameters change the model."""
    step = jitted_step(cfg)
    if all(r.plant is None for r in realized):
        return step
    leaves = jax.tree_util.tree_leaves(get_physics(cfg).model)
    fields = _varying_leaves(cfg)
    models = [load_model(cfg) if r.plant is None else dist.apply_plant_params(load_model(cfg), r.plant) for r in realized]
    varying = tuple(np.stack([_leaf_value(m, name) for m in models]).astype(np.asarray(leaves[i]).dtype) for i, name in fields)
    if all(np.array_equal(v, np.broadcast_to(np.asarray(leaves[i]), v.shape)) for v, (i, _) in zip(varying, fields)):
        return step  # every edit was the identity: the plain step, bit for bit
    model_step, varying = _model_step(cfg), tuple(jnp.asarray(v) for v in varying)
    return lambda x, u, f: model_step(x, u, f, varying)


def stop_checks(duration: float, control_dt: float) -> dict[int, float]:
    """Tick index -> time of the progress chunk ends where systems/runner.py checks for a failure."""
    checks = {}
    for t in np.linspace(0.0, duration, PROGRESS_STEPS + 1)[1:]:
        checks.setdefault(math.ceil(t / control_dt - 1e-9), float(t))
    return checks


def rollout_cell(scenario: sc.Scenario, config: Config, pushes: list[PushSpec], seeds: list[int],
                 progress: bool = False) -> Rollout:
    """Simulate one cell's trials (push i and planner seed i per trial) together and judge them."""
    trials = [trial_scenario(scenario, config, p, s) for p, s in zip(pushes, seeds)]
    return rollout_trials(trials, f"{config.method} {config.cell}", progress)


def rollout_trials(trials: list[sc.Scenario], desc: str = "trials", progress: bool = False) -> Rollout:
    """Simulate validated trial scenarios that differ only in random_seed and disturbances, as one batch.

    Controller !DynaFlow (its planner checkpoint and settings) or !HoldPose; each trial's planner noise keys
    come from its random_seed."""
    scenario = trials[0]
    check_scenario(scenario)
    cfg, ctrl = sc.robot_config(scenario), scenario.controller
    dt, B, H = cfg.control_dt, len(trials), cfg.horizon
    ticks = math.ceil(scenario.duration / dt - 1e-9)
    realized = [realize_disturbances(s) for s in trials]
    force = push_forces(realized, dt, ticks)
    segments = command_segments(scenario)
    step = plant_step(cfg, realized)  # with the pushes as the trunk force
    core = plan = None
    if isinstance(ctrl, sc.DynaFlow):
        checkpoint = sc.resolve_path(ctrl.planner.checkpoint, "controller.planner.checkpoint", "DynaFlow checkpoint")
        plan = flow_sampler(str(checkpoint), ctrl.planner.flow_steps, cfg)
        core = RecedingHorizon(B, H, ctrl.actions_per_plan, ctrl.latency_ticks, dtype=np.float32,
                               ensemble_plans=ctrl.ensemble_plans)
    seeds = [s.random_seed for s in trials]
    fixed = None if plan is None else ctrl.planner.fixed_noise_seed
    height, up_z = failure_limits(cfg, scenario.failure)
    checks = stop_checks(scenario.duration, dt) if scenario.stop_on_failure else {}

    x = np.tile(initial_state(scenario.robot, cfg), (B, 1)).astype(np.float32)
    delay, noise, link = _planner_input_and_link(realized, seeds, x)
    X, U = np.empty((B, ticks + 1, S.STATE_DIM), np.float32), np.zeros((B, ticks, S.ACTION_DIM), np.float32)
    X[:, 0] = x
    stop, t_end = np.full(B, ticks), np.full(B, scenario.duration)
    stopped = np.zeros(B, bool)
    for k in tqdm(range(ticks), desc=desc, unit="tick", leave=False, disable=not progress):
        if core is not None:
            seen = x if delay is None else delay.output(x)
            if delay is not None:
                delay.push(x)
            if core.wants_plan(k):  # a plan with a NaN/inf is not used: that trial keeps its last plan
                command = command_at(segments, k * dt)
                seen = seen.astype(np.float64) if noise is None else noise.apply(k, seen)
                c = conditioning(seen, np.full(B, int(round(command[0]))), np.tile(command[1:], (B, 1)))
                keys = [fixed if fixed is not None else plan_key(s, k // ctrl.actions_per_plan) for s in seeds]
                core.submit(k, *plan(seen, c, keys))
            U[:, k] = core.action(k)
        applied = U[:, k] if link is None else link.step(k, U[:, k])
        x = X[:, k + 1] = np.asarray(step(x, applied, force[:, k].astype(np.float32)))
        if k + 1 in checks:
            new = ~stopped & (S.failed(x, height, up_z) | ~np.isfinite(x).all(axis=-1))
            stop[new], t_end[new] = k + 1, checks[k + 1]
            stopped |= new
            if stopped.all():
                break
    X, U = X[:, : k + 2], U[:, : k + 1]
    return Rollout(X, U, *judge(X, stop, t_end, dt, height, up_z))


def judge(X: np.ndarray, stop: np.ndarray, t_end: np.ndarray, dt: float, height: float, up_z: float) -> tuple:
    """Each trial's (survived, fall_time, base_height_min, distance, failure) from its states X (B, K+1, 37) up to
    tick stop[b] (t_end[b]: when it stopped), as the Drake path judges them; a non-finite state (MJX's physics
    diverged) is a failure, and the figures come from the finite states before it."""
    B = len(X)
    finite = np.isfinite(X).all(axis=-1)  # MJX's state turns NaN when its physics diverges, and stays so
    fell = S.failed(X, height, up_z)  # False for a NaN state
    failed = fell | ~finite
    survived = np.array([not failed[b, : stop[b] + 1].any() for b in range(B)])
    first_bad = np.where(finite.all(axis=1), X.shape[1], np.argmin(finite, axis=1))
    diverged = (first_bad <= stop) & (first_bad < np.where(fell.any(axis=1), np.argmax(fell, axis=1), X.shape[1]))
    fall = [None if survived[b] else float((first_bad[b] - 1) * dt) if diverged[b] else min(int(np.argmax(failed[b])) * dt, float(t_end[b]))
            for b in range(B)]  # a divergence: the time of the step that gave the first non-finite state, as on Drake
    failure = [None if survived[b] else f"physics diverged at t = {fall[b]:.3f} s" if diverged[b] else f"fell at t = {fall[b]:.3f} s"
               for b in range(B)]
    last = np.minimum(np.minimum(stop, X.shape[1] - 1), first_bad - 1)  # the last finite state judged
    hmin = np.array([X[b, : last[b] + 1, 2].min() for b in range(B)], dtype=float)
    distance = (X[np.arange(B), last, 0] - X[:, 0, 0]).astype(float)  # along +x: the start heading of the keyframe
    return survived, fall, hmin, distance, failure


def _planner_input_and_link(realized: list[Disturbances], seeds: list[int], x0: np.ndarray):
    """The trials' DelayLine (observation latency), EstimateNoise and CommandLink, each None if no trial has it."""
    none = dist.LatencySpec(0, 0, 0.0, 0.0, 1)
    lat = [r.latency or (0, none) for r in realized]
    delay = link = noise = None
    if any(spec.observation_ticks for _, spec in lat):
        delay = dist.DelayLine([spec.observation_ticks for _, spec in lat], x0, x0.dtype)
    if any(r.latency is not None for r in realized):
        link = dist.CommandLink([spec for _, spec in lat], seeds, [i for i, _ in lat], dtype=np.float32)
    if any(r.noise is not None for r in realized):
        noise = dist.EstimateNoise([r.noise[1] if r.noise else None for r in realized], seeds,
                                   [r.noise[0] if r.noise else 0 for r in realized])
    return delay, noise, link


def run_chunk(scenario: sc.Scenario, spec: Spec, config: Config, items: list[tuple[Point, int]], progress: bool = False,
              checkpoint: str | None = None) -> list[dict]:
    """results.jsonl records of one chunk's (point, trial) items of a config, simulated as one batch (wall_s: the
    chunk's wall time per trial). `checkpoint`: where this process finds config.checkpoint (the records keep config's)."""
    t0 = time.perf_counter()
    local = config if checkpoint is None else dataclasses.replace(config, checkpoint=checkpoint)
    trials = [trial_scenario(scenario, local, spec.draw_push(i), spec.trial_seed(i), trial_extra(spec, p)) for p, i in items]
    r = rollout_trials(trials, f"{config.method} {config.cell}", progress)
    wall = (time.perf_counter() - t0) / len(items)
    return [make_record(config, p, i, spec.draw_push(i), spec.trial_seed(i), r.survived[b], r.fall_time[b],
                        r.base_height_min[b], r.distance[b], wall, BACKEND, r.failure[b]) for b, (p, i) in enumerate(items)]
