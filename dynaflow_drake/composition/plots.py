"""The run plot: base height, pitch, forward speed vs command, and the foot-contact pattern (PNG bytes)."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure

from dynaflow_drake.physics.model import FOOT_GEOMS
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.failure import failure_limits
from dynaflow_drake.robot.low_level import LOW_STATE


def plot_run(built, result) -> bytes:
    """A 4-panel PNG of a run (contact = positive foot force in low_state)."""
    times, X = result.states()
    t_tick = result.logs["time"]
    height, _ = failure_limits(built.cfg, built.scenario.failure)
    fig = Figure(figsize=(9, 9), constrained_layout=True)
    ax = fig.subplots(4, 1, sharex=True)
    ax[0].plot(times, X[:, 2], label="base height")
    ax[0].axhline(height, color="tab:red", linestyle="--", label="failure height")
    ax[0].set_ylabel("height (m)")
    ax[0].legend(loc="lower left")
    ax[1].plot(times, np.degrees(S.pitch(X)))
    ax[1].set_ylabel("pitch (deg, + nose down)")
    ax[2].plot(times, S.body_linear_velocity(X)[:, 0], label="forward speed (base frame)")
    ax[2].step(t_tick, result.logs["command"][:, 1], where="post", label="commanded v_x")
    ax[2].set_ylabel("speed (m/s)")
    ax[2].legend(loc="lower right")
    contact = result.logs["low_state"][:, LOW_STATE["foot_force"]] > 0
    dt = built.cfg.control_dt
    for leg in range(contact.shape[1]):
        on = t_tick[contact[:, leg]]
        ax[3].broken_barh([(t, dt) for t in on], (leg - 0.4, 0.8), color="black")
    ax[3].set_yticks(range(len(FOOT_GEOMS)), [g.split("_")[0] for g in FOOT_GEOMS])
    ax[3].invert_yaxis()
    ax[3].set_ylabel("foot contact")
    ax[3].set_xlabel("time (s)")
    fig.suptitle(built.scenario.description or type(built.scenario.controller).__name__)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()
