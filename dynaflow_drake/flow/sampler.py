"""Algorithm 2: Euler integration of the flow from Gaussian noise, batched."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dynaflow_drake.flow import oscillation
from dynaflow_drake.flow.model import FlowModel
from dynaflow_drake.flow.paths import target_to_velocity
from dynaflow_drake.robot import state as S


def initial_noise(model: FlowModel, key, batch: int):
    """Z_0 ~ N(0, I) of shape (batch, H, flow_dim).

    Drawn at the widest flow dimension (states + actions) and sliced, so the same key gives every
    method the same state noise (the fixed initial sample of the TRE protocol).
    """
    widest = S.STATE_DIM + S.ACTION_DIM
    return jax.random.normal(key, (batch, model.horizon, widest))[..., : model.method.flow_dim]


def sample(model: FlowModel, params, x0, cond, z0, flow_steps: int = 1, final_rollout: bool = True, gain_table=None):
    """Integrate Z from z0 with `flow_steps` Euler steps of size 1/flow_steps.

    Returns (states (B,H,37), actions (B,H,12) or None). For DynaFlow the states are Φ(x0, actions)
    of the last step's predicted actions: feasible by construction. With final_rollout=False
    DynaFlow returns (None, actions) and skips that last MJX rollout, for callers that roll the
    actions out with MuJoCo C (the same Φ, faster on a CPU). For the baselines the states are the
    integrated flow variable (SA-State for `sa`); SA's actions are its action channels. `gain_table` (G, 12): the
    actions scaled about their mean (flow.oscillation), DynaFlow's before Φ rolls them out, SA's after the flow
    (its states stay its own prediction).
    """
    if flow_steps < 1:
        raise ValueError(f"flow_steps: expected >= 1, got {flow_steps}")
    z = z0
    batch = z0.shape[0]
    actions = rolled = None
    for k in range(flow_steps):
        t = jnp.full((batch,), k / flow_steps, z.dtype)
        if k == flow_steps - 1 and model.method.name == "dynaflow" and (gain_table is not None or not final_rollout):
            actions = model.net.apply(params, z, model.encode_cond(cond), t)
            if gain_table is not None:
                actions = oscillation.scale(actions, cond, gain_table)
            return (model.rollout()(x0, actions) if final_rollout else None), actions
        z1_hat, actions, rolled = model.predict_x1(params, z, cond, t, x0)
        z = z + (1.0 / flow_steps) * target_to_velocity(z1_hat, z, t)
    if rolled is not None:
        return rolled, actions
    if actions is None:
        return model.states_from_flow(z), None
    actions = jnp.clip(z[..., 37:], -1.0, 1.0)
    return model.states_from_flow(z), (actions if gain_table is None else oscillation.scale(actions, cond, gain_table))
