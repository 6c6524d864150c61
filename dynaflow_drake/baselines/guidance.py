"""The Guidance baseline: Vanilla State Flow sampling steered by the gradient of a differentiable SAE.

G(X) = Σ_i |f(x_i, ID(x_i, x_{i+1})) - x_{i+1}|^2 over the H transitions of a plan X from x0 (x_{-1} = x0),
with ID the learned inverse-dynamics model and f Φ's one-step map in MJX (float32, differentiable): the
SAE with the numerical solver replaced by the network. Each Euler step of Vanilla sampling is followed by
`steps` classifier-guidance steps on the flow variable z (the normalized states):

    z <- z + Δt (Ẑ1(z) - z) / (1 - t),    then `steps` times  z <- z - scale · ∇_z G(denormalize(z)),

so `scale` is in normalized-state units per unit of squared raw-state residual, and the gradient flows
through both f and ID. With one Euler step (the default) the guidance is gradient descent on the final
sample; with N Euler steps it acts after each, and the flow continues from the guided z. scale = 0 is Vanilla.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dynaflow_drake.batching import SUB_BATCH
from dynaflow_drake.flow.paths import target_to_velocity
from dynaflow_drake.physics.mjx_rollout import get_physics


def sae_objective(step, inverse_dynamics, x0, X):
    """G per plan (B,): summed squared one-step residuals of plans X (B, H, 37) from x0 (B, 37) under f with ID's actions.

    f runs batching.SUB_BATCH transitions at a time (jax.lax.map), as the SAE solver does (see there)."""
    prev = jnp.concatenate([x0[:, None], X[:, :-1]], axis=1)
    u = inverse_dynamics(prev, X)
    flat = lambda a: a.reshape(-1, a.shape[-1])
    reached = jax.lax.map(lambda a: step(*a), (flat(prev), flat(u)), batch_size=SUB_BATCH).reshape(X.shape)
    return jnp.sum((reached - X) ** 2, axis=(1, 2))


def guided_sample(model, params, inverse_dynamics, x0, cond, z0, scale: float, flow_steps: int = 1, steps: int = 1):
    """Raw states (B, H, 37) of Vanilla sampling from z0 with `steps` guidance steps of `scale` after every Euler step."""
    step = get_physics(model.robot).step

    def objective(z):
        return jnp.sum(sae_objective(step, inverse_dynamics, x0, model.states_from_flow(z)))

    z = z0
    for k in range(flow_steps):
        t = jnp.full((z.shape[0],), k / flow_steps, z.dtype)
        z1_hat, _, _ = model.predict_x1(params, z, cond, t, x0)
        z = z + (1.0 / flow_steps) * target_to_velocity(z1_hat, z, t)
        z = jax.lax.fori_loop(0, steps, lambda _, z: z - scale * jax.grad(objective)(z), z)
    return model.states_from_flow(z)
