"""The batched executor: B trials of one scenario stepped together as a jitted scan over control ticks (JAX/MJX).

It runs the Drake diagram's closed loop (station.build_diagram) tick by tick with the same cores: per tick the
observation core (control.observation: the station's observer, then the controller's input, each a delay line and
per-tick noise), the controller (composition.batched_control: the planner's sampling through the receding-horizon
core, an expert, or the hold), the command link (control.command_link), and one vmapped MJX control step with the
tick's trunk wrench and each trial's edited model (composition.batched_plant). Every per-tick draw (noise, link,
planner keys) is made beforehand by the same functions the Drake systems use. Observation and conditioning run in
float64 as on the Drake path; network and plant in float32. Trials are judged as the Drake runner judges them
(control.judge): the run stops at the first check that finds a failed or non-finite state (MJX's physics diverged).

The compiled loop is a scan over CHUNK ticks, called chunk after chunk (one program for every duration, and a stop
once every trial has stopped). Its records equal those of separately compiled steps and plans bit for bit for batches
of up to a few hundred trials; for larger ones XLA:CPU rounds the MJX step inside the loop's program differently
(float32 rounding, measured 1e-4 after two steps at 1000 trials), as it does for other batch widths.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from dynaflow_drake.composition import batched_control, batched_plant
from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.station import command_segments, initial_state, observer_noise_std, realize_disturbances
from dynaflow_drake.control import command_link as link_core
from dynaflow_drake.control import judge
from dynaflow_drake.control import observation as obs
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.failure import failure_limits
from dynaflow_drake.systems.command_source import command_at

CHUNK = 50  # control ticks per call of the compiled loop
DELAY_SLOTS = 8  # observation delay lines hold this many ticks (more if a trial's delay is longer)


@dataclasses.dataclass
class Rollout:
    """One batch's trials: states x_k (B, K+1, 37) and actions u_k (B, K, 12) for the K ticks simulated (the loop
    ends early once every trial has stopped), and each trial's outcome as the Drake runner judges it."""

    states: np.ndarray
    actions: np.ndarray
    survived: np.ndarray
    fall_time: list
    base_height_min: np.ndarray
    distance: np.ndarray
    failure: list  # per trial: None, or why it failed (a fall, or "physics diverged at t = ...")


def check_scenario(scenario: sc.Scenario) -> None:
    """Refuse what the batched executor does not model (the Drake backend does)."""
    if isinstance(scenario.controller, sc.DynaFlow) and scenario.controller.max_latency_ms is not None:
        raise UserInputError("controller.max_latency_ms: a wall-clock deadline has no meaning for a batched plan; "
                             "use --backend drake")
    if not isinstance(scenario.controller, (sc.DynaFlow, sc.Expert, sc.HoldPose)):
        raise UserInputError(f"controller: the batched executor runs !DynaFlow, !Expert and !HoldPose, got "
                             f"!{type(scenario.controller).__name__}; use --backend drake")


def rollout_trials(trials: list[sc.Scenario], desc: str = "trials", progress: bool = False) -> Rollout:
    """Simulate validated trial scenarios that differ only in random_seed and disturbances, as one batch (one per
    model structure, batched_plant.structure, merged back in the trials' order)."""
    scenario = trials[0]
    check_scenario(scenario)
    cfg = sc.robot_config(scenario)
    ticks = math.ceil(scenario.duration / cfg.control_dt - 1e-9)
    realized = [realize_disturbances(s, cfg, ticks) for s in trials]
    groups: dict = {}
    for b, r in enumerate(realized):
        groups.setdefault(batched_plant.structure(r), []).append(b)
    if len(groups) == 1:
        return _rollout(trials, realized, next(iter(groups)), desc, progress)
    parts = {key: _rollout([trials[b] for b in idx], [realized[b] for b in idx], key, desc, progress)
             for key, idx in groups.items()}
    return _merge(parts, groups, len(trials))


def _merge(parts: dict, groups: dict, B: int) -> Rollout:
    """The groups' rollouts in the trials' order; a group that stopped early is padded with its last tick."""
    T = max(r.states.shape[1] for r in parts.values())
    X, U = np.empty((B, T, S.STATE_DIM), np.float32), np.zeros((B, T - 1, S.ACTION_DIM), np.float32)
    survived, fall, hmin, distance, failure = np.zeros(B, bool), [None] * B, np.zeros(B), np.zeros(B), [None] * B
    for key, idx in groups.items():
        r = parts[key]
        X[idx] = np.pad(r.states, ((0, 0), (0, T - r.states.shape[1]), (0, 0)), mode="edge")
        U[idx, : r.actions.shape[1]] = r.actions
        survived[idx], hmin[idx], distance[idx] = r.survived, r.base_height_min, r.distance
        for j, b in enumerate(idx):
            fall[b], failure[b] = r.fall_time[j], r.failure[j]
    return Rollout(X, U, survived, fall, hmin, distance, failure)


def _rollout(trials: list[sc.Scenario], realized: list, key: tuple, desc: str, progress: bool) -> Rollout:
    """rollout_trials for trials of one model structure."""
    scenario = trials[0]
    cfg = sc.robot_config(scenario)
    dt, B = cfg.control_dt, len(trials)
    ticks = math.ceil(scenario.duration / dt - 1e-9)
    seeds = [s.random_seed for s in trials]
    controller = batched_control.make(scenario.controller, cfg, seeds, ticks)
    sees = not isinstance(scenario.controller, sc.HoldPose)
    x0 = np.tile(initial_state(scenario.robot, cfg), (B, 1)).astype(np.float32)
    stage_key, buffers, delays, noise = _stages(scenario, realized, seeds, x0, ticks) if sees else (None, (), (), ())
    link, arrivals = _link(realized, ticks)
    fields = batched_plant.trial_fields(cfg, realized, key)
    segments = command_segments(scenario)
    inputs = {"k": np.arange(ticks, dtype=np.int64), "command": np.array([command_at(segments, k * dt) for k in range(ticks)]),
              "wrench": np.stack([np.zeros((ticks, 6)) if r.wrench is None else r.wrench[:ticks] for r in realized],
                                 axis=1).astype(np.float32),
              "noise": noise, "arrivals": arrivals, "controller": controller.inputs}
    run = _program(cfg, controller.act, stage_key, key, fields is not None, sc.friction_compensation(scenario.robot))
    carry = (x0, controller.state, buffers, link)
    static_args = (controller.args, delays, fields)

    height, up_z = failure_limits(cfg, scenario.failure)
    checks = judge.check_ticks(scenario.duration, dt) if scenario.stop_on_failure else {}
    X, U = [x0[:, None]], []
    stop, t_end, stopped = np.full(B, ticks), np.full(B, scenario.duration), np.zeros(B, bool)
    end = ticks
    with jax.enable_x64(True):  # observation and conditioning in float64; the plant and the network trace in float32
        for k0 in tqdm(range(0, ticks, CHUNK), desc=desc, unit="chunk", leave=False, disable=not progress):
            n = min(CHUNK, ticks - k0)
            carry, (Xc, Uc) = run(carry, _chunk(inputs, k0, n), static_args)
            X.append(np.asarray(Xc)[:n].transpose(1, 0, 2))
            U.append(np.asarray(Uc)[:n].transpose(1, 0, 2))
            for j in sorted(t for t in checks if k0 < t <= k0 + n):
                x = X[-1][:, j - k0 - 1]
                new = ~stopped & (S.failed(x, height, up_z) | ~np.isfinite(x).all(axis=-1))
                stop[new], t_end[new] = j, checks[j]
                stopped |= new
                if stopped.all():
                    end = j
                    break
            if end < ticks:
                break
    X, U = np.concatenate(X, axis=1)[:, : end + 1], np.concatenate(U, axis=1)[:, :end]
    return Rollout(X, U, *judge.trials(X, stop, t_end, dt, height, up_z))


def _chunk(inputs, k0: int, n: int):
    """The per-tick inputs of ticks [k0, k0 + CHUNK), the ticks past the run's end padded with its last tick's."""
    def cut(a):
        a = np.asarray(a)[k0:k0 + n]
        return a if n == CHUNK else np.concatenate([a, np.repeat(a[-1:], CHUNK - n, axis=0)])

    return jax.tree_util.tree_map(cut, inputs)


def _stages(scenario: sc.Scenario, realized: list, seeds: list[int], x0: np.ndarray, ticks: int):
    """The two observation stages the diagram chains (the station's observer, then the controller's input), each a
    delay line of DELAY_SLOTS ticks (or more) with the trials' delays (0: none), and, when any stage has noise, every
    stage's per-tick additive (ticks, B, 37) and rotation (ticks, B, 3) noise (zeros where a trial has none). A
    delay of 0 and zero noise leave the state as it is, bit for bit, so every batch runs the same two stages."""
    B = len(realized)
    latency, std = scenario.robot.observation.latency_ticks, observer_noise_std(scenario.robot)
    delays = [np.full(B, latency), np.array([r.observation_delay for r in realized])]
    slots = max(DELAY_SLOTS, int(max(d.max() for d in delays)))
    observer = np.stack([obs.state_noise(std, s, ticks) for s in seeds], axis=1) if std.any() else None
    planner = None
    if any(r.observation_noise is not None for r in realized):
        planner = np.stack([np.zeros((ticks, obs.NOISE_DIM)) if r.observation_noise is None else r.observation_noise[:ticks]
                            for r in realized], axis=1)
    noisy = observer is not None or planner is not None
    noise = ()
    if noisy:
        observer = np.zeros((ticks, B, S.STATE_DIM)) if observer is None else observer
        planner = obs.noise_parts(np.zeros((ticks, B, obs.NOISE_DIM)) if planner is None else planner)
        noise = ({"additive": observer, "rotation": np.zeros((ticks, B, 3))}, {"additive": planner[0], "rotation": planner[1]})
    buffers = tuple(np.repeat(x0.astype(np.float64)[:, None], slots, axis=1) for _ in delays)
    return (slots, noisy), buffers, tuple(d.astype(np.int64) for d in delays), noise


def _link(realized: list, ticks: int):
    """The command link's start and each command's arrival tick (ticks, B): as sent (tick k arrives at k) for the
    trials without a link, which leaves their actions as they are, bit for bit."""
    arrivals = np.stack([np.arange(ticks) if r.command_arrivals is None else r.command_arrivals[:ticks] for r in realized],
                        axis=1).astype(np.int64)
    slots = int(np.max(np.where(arrivals >= 0, arrivals - np.arange(ticks)[:, None], 0))) + 1
    return link_core.link_state(len(realized), slots, S.ACTION_DIM, np.float32), arrivals


@functools.lru_cache(maxsize=16)
def _program(cfg, act, stage_key, structure: tuple, varying: bool, compensation=None):
    """The jitted scan over CHUNK ticks for one configuration: the controller's act (cached per its settings), the
    observation stages' shape (None: the controller sees nothing), the model structure, whether the trials step
    their own models, and the motors' friction compensation (None: none)."""
    step = batched_plant.step_fn(cfg, structure, varying, compensation)

    def tick(carry, xs, args):
        x, state, buffers, link = carry
        controller_args, delays, fields = args
        k, seen, new_buffers = xs["k"], x.astype(jnp.float64), []
        for i, (buffer, d) in enumerate(zip(buffers, delays)):
            out = obs.delayed(buffer, seen, d, jnp)
            new_buffers.append(obs.push(buffer, seen, jnp))
            if xs["noise"]:
                out = obs.corrupt(out, xs["noise"][i]["additive"], xs["noise"][i]["rotation"], jnp)
            seen = out
        state, u = act(state, k, seen, xs["command"], xs["controller"], controller_args)
        link, applied = link_core.link_step(link, k, u, xs["arrivals"], jnp)
        with jax.enable_x64(False):
            x = step(x, applied.astype(jnp.float32), xs["wrench"], fields)
        return (x, state, tuple(new_buffers), link), (x, u)

    @jax.jit
    def run(carry, xs, args):
        return jax.lax.scan(lambda c, x: tick(c, x, args), carry, xs)

    return run
