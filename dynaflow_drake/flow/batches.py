"""Random H-windows gathered on device from whole trajectories (no 2.8 M-window copy in memory).

A window at (trajectory n, time t) is x0 = states[n, t], X1 = states[n, t+1 : t+1+H],
U = actions[n, t : t+H], c = conditioning(x0, gait[n, t], commands[n, t]). Base x/y are made
relative to x0 (x0 gets x = y = 0): the floor is flat, so Φ is invariant to that shift and the
planner applies the same shift at run time.

With `constant_command`, only the windows whose command and gait stay those of their first tick until their
last action are drawn: the run-time planner conditions on the command it has now and assumes it holds for the
plan, while a window that crosses a command change (about 40 % of the command-rich preset's) asks it to foresee
a change it cannot see.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.data.command_gap import constant_command_windows
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.errors import UserInputError


def device_arrays(ds, traj_idx, horizon: int, constant_command: bool = False) -> dict:
    """The arrays of the chosen trajectories on device; windows need T > horizon. With constant_command, also
    "starts": the (trajectory, start) pairs of the windows without a command or gait change (the sampler's pool)."""
    T = ds.states.shape[1]
    if T <= horizon:
        raise UserInputError(f"dataset: trajectories have {T} steps, need more than the horizon {horizon}")
    idx = np.asarray(traj_idx)
    arrays = {
        "states": jnp.asarray(ds.states[idx], jnp.float32),
        "commands": jnp.asarray(ds.commands[idx], jnp.float32),
        "gait": jnp.asarray(ds.gait[idx], jnp.int32),
    }
    if ds.actions is not None:
        arrays["actions"] = jnp.asarray(ds.actions[idx], jnp.float32)
    if constant_command:
        n, t = np.nonzero(constant_command_windows(ds.commands[idx], ds.gait[idx], horizon))
        if not len(n):
            raise UserInputError(f"constant_command_windows: no window of {horizon} steps keeps its command and gait "
                                 "in this dataset; turn the key off or use longer command periods")
        arrays["starts"] = jnp.asarray(np.stack([n, t], axis=-1), jnp.int32)
    return arrays


def windows_at(arrays: dict, n, t, horizon: int) -> dict:
    """Windows for trajectory indices n (M,) and start times t (M,) into `arrays`."""
    offsets = t[:, None] + 1 + jnp.arange(horizon)[None, :]
    x0 = arrays["states"][n, t]
    X1 = arrays["states"][n[:, None], offsets]
    shift = jnp.zeros(37, x0.dtype).at[:2].set(1.0) * x0
    batch = {
        "x0": x0 - shift,
        "X1": X1 - shift[:, None, :],
        "cond": conditioning(x0, arrays["gait"][n, t], arrays["commands"][n, t], xp=jnp),
    }
    if "actions" in arrays:
        batch["U"] = arrays["actions"][n[:, None], offsets - 1]
    return batch


def sample_windows(arrays: dict, key, batch: int, horizon: int, mix_windows: int = 0) -> dict:
    """`batch` uniformly random windows (jit-able; `arrays` is a jit argument, not a constant); with mix_windows > 0,
    that many of them from the trajectories in arrays["mix"] (a second set of arrays, e.g. recovery data)."""
    if mix_windows:
        km, kd = jax.random.split(key)
        main = {k: v for k, v in arrays.items() if k != "mix"}
        parts = (_uniform_windows(main, kd, batch - mix_windows, horizon), _uniform_windows(arrays["mix"], km, mix_windows, horizon))
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), *parts)
    return _uniform_windows(arrays, key, batch, horizon)


def _uniform_windows(arrays: dict, key, batch: int, horizon: int) -> dict:
    if "starts" in arrays:  # uniform over the constant-command windows
        pick = arrays["starts"][jax.random.randint(key, (batch,), 0, arrays["starts"].shape[0])]
        return windows_at(arrays, pick[:, 0], pick[:, 1], horizon)
    N, T = arrays["states"].shape[:2]
    kn, kt = jax.random.split(key)
    n = jax.random.randint(kn, (batch,), 0, N)
    t = jax.random.randint(kt, (batch,), 0, T - horizon)
    return windows_at(arrays, n, t, horizon)
