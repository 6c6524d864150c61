"""The one-step dynamics gap: from the same state and action, MuJoCo's next state vs the Drake plant's.

Transitions are dataset-like: the expert rolled closed-loop in MuJoCo C (physics.mujoco_rollout, Φ's
semantics) from the keyframe, one command per episode (uniform over the expert's command range, its gaits
in turn), states kept until an episode fails. Each pair (x, u) is then stepped once in MuJoCo and once in a
DrakeGo1Plant (state set, action fixed, one control_dt simulated).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from pydrake.systems.analysis import Simulator

from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.drake_go1 import DrakeGo1Plant


def expert_transitions(expert, cfg: Go1Config, episodes: int, steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(X (N, 37), U (N, 12)): the states and actions of `episodes` closed-loop expert episodes of `steps` ticks."""
    rng = np.random.default_rng(seed)
    low, high = expert.command_range
    command = rng.uniform(low, high, (episodes, 3)).astype(np.float32)
    gait = np.array([expert.gait_ids[i % len(expert.gait_ids)] for i in range(episodes)], np.int32)
    act = jax.jit(expert.act)
    carry = expert.init_carry(jax.random.PRNGKey(seed), episodes)
    rollout = MujocoRollout(cfg)
    x = np.repeat(keyframe_state(cfg)[None], episodes, axis=0)
    alive = np.ones(episodes, bool)
    xs, us = [], []
    for _ in range(steps):
        carry, u = act(carry, jnp.asarray(x, jnp.float32), command, gait)
        u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        alive &= ~S.failed(x, cfg.fail_height_tracking, cfg.fail_min_up_z)
        xs.append(x[alive]), us.append(u[alive])
        x = np.stack([rollout.step(xi, ui) for xi, ui in zip(x, u)])
    return np.concatenate(xs), np.concatenate(us)


def mujoco_next(X: np.ndarray, U: np.ndarray, cfg: Go1Config) -> np.ndarray:
    """MuJoCo's state after one control tick from each (x, u)."""
    rollout = MujocoRollout(cfg)
    return np.stack([rollout.step(x, u) for x, u in zip(X, U)])


def drake_next(X: np.ndarray, U: np.ndarray, robot, cfg: Go1Config) -> tuple[np.ndarray, float]:
    """The Drake plant's state after one control tick from each (x, u), and the wall seconds it took."""
    plant = DrakeGo1Plant(robot, cfg, keyframe_state(cfg))
    sim = Simulator(plant)
    context = sim.get_context()
    action = plant.GetInputPort("action")
    out = np.empty_like(X)
    t0 = time.perf_counter()
    for i, (x, u) in enumerate(zip(X, U)):
        context.SetTime(0.0)
        plant.set_state(context, x)
        action.FixValue(context, u)
        sim.Initialize()
        sim.AdvanceTo(cfg.control_dt)
        out[i] = plant.GetOutputPort("state").Eval(context)
    return out, time.perf_counter() - t0


def _quat_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)))


def group_gap(X: np.ndarray, next_a: np.ndarray, next_b: np.ndarray) -> dict:
    """Per state group: RMS of next_b - next_a, RMS of the one-step change next_a - X (the scale), and their ratio;
    plus the orientation gap as an angle (deg)."""
    out = {}
    for name, sl in S.GROUPS.items():
        gap = float(np.sqrt(np.mean((next_b[:, sl] - next_a[:, sl]) ** 2)))
        change = float(np.sqrt(np.mean((next_a[:, sl] - X[:, sl]) ** 2)))
        out[name] = {"rms_gap": gap, "rms_step_change": change, "relative": gap / change if change > 0 else None}
    angle = _quat_angle_deg(next_a[:, S.BASE_QUAT], next_b[:, S.BASE_QUAT])
    out["orientation"]["angle_deg_mean"], out["orientation"]["angle_deg_p95"] = float(angle.mean()), float(np.percentile(angle, 95))
    return out
