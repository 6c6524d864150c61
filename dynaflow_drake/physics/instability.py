"""MuJoCo's warnings as data: a step that warns has diverged, and no warning is printed or logged to a file.

MuJoCo's default warning handler prints and appends to MUJOCO_LOG.TXT in the current directory; on a
NaN/huge acceleration, position or velocity it then resets the simulation to the model's qpos0, so a
diverged run would go on from a standing pose and look fine. `install()` (done by physics.model.load_model)
keeps the messages in memory instead (`take_messages()`: a run writes them into its own folder), and
`step(m, d, nstep)` clears the warning counters, steps, and returns the warnings the step raised: a caller
marks its state non-finite from then on, so divergence is a failure, never a reset.
"""

from __future__ import annotations

import collections
import threading

import mujoco

MAX_MESSAGES = 200  # kept per process between two take_messages(); older ones are dropped
_MESSAGES: collections.deque = collections.deque(maxlen=MAX_MESSAGES)
_LOCK = threading.Lock()
_installed = False


def install() -> None:
    """Route MuJoCo's warnings of this process into memory (idempotent)."""
    global _installed
    with _LOCK:
        if not _installed:
            mujoco.set_mju_user_warning(_MESSAGES.append)
            _installed = True


def take_messages() -> list[str]:
    """MuJoCo's warning messages since the last call, oldest first."""
    with _LOCK:
        out = list(_MESSAGES)
        _MESSAGES.clear()
    return out


def step(m: mujoco.MjModel, d: mujoco.MjData, nstep: int = 1) -> list[str]:
    """mj_step nstep times; the names of the warnings raised (e.g. ["BADQACC"]), [] for a clean step."""
    for w in d.warning:
        w.number = 0
    mujoco.mj_step(m, d, nstep=nstep)
    return [mujoco.mjtWarning(i).name.removeprefix("mjWARN_") for i, w in enumerate(d.warning) if w.number]
