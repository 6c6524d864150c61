"""A trained flow model in memory: method, network, parameters and normalizers, plus its x1-prediction."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

from dynaflow_drake.data.conditioning import COND_SLICES, network_columns
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.dit import DiT1D
from dynaflow_drake.flow.methods import Method
from dynaflow_drake.physics.mjx_rollout import get_physics
from dynaflow_drake.robot.config import Go1Config


@dataclasses.dataclass(frozen=True)
class FlowModel:
    """Everything sampling and training need besides the parameters."""

    train_config: TrainConfig
    robot: Go1Config
    state_norm: Any  # .normalize(x, xp) / .denormalize(y, xp)
    cond_norm: Any
    network_dtype: str = "float32"  # the network's compute dtype (training may use bfloat16; sampling float32)

    @property
    def method(self) -> Method:
        return Method(self.train_config.method)

    @property
    def net(self) -> DiT1D:
        return self.method.network(self.train_config.model, jnp.dtype(self.network_dtype))

    @property
    def horizon(self) -> int:
        return self.train_config.horizon

    def init_params(self, key):
        """Fresh network parameters."""
        z = jnp.zeros((1, self.horizon, self.method.flow_dim))
        c = jnp.zeros((1, self.cond_norm.mean.shape[-1]))
        return self.net.init(key, z, c, jnp.zeros((1,)))

    def encode_cond(self, cond):
        """The network's normalized conditioning input from raw c (B, 39) (network_input, normalized)."""
        return self.cond_norm.normalize(network_input(cond, self.train_config, jnp), jnp)

    def rollout(self) -> Callable:
        """Batched Φ (float32, highest matmul precision), its scan unrolled as the training config says."""
        phys, unroll = get_physics(self.robot), self.train_config.phi_unroll
        return lambda x0, U: phys.rollout_batch(x0, U, unroll)

    def predict_x1(self, params, z_t, cond, t, x0):
        """(Ẑ1, actions or None, raw rollout or None) for flow states z_t (B,H,D), raw cond (B,39), t (B,), raw x0 (B,37)."""
        out = self.net.apply(params, z_t, self.encode_cond(cond), t)
        return self.method.predict(out, x0, self.rollout(), lambda X: self.state_norm.normalize(X, jnp))

    def states_from_flow(self, z):
        """Raw states (B,H,37) from flow variables (B,H,D)."""
        return self.state_norm.denormalize(z[..., :37], jnp)


def network_input(cond, config: TrainConfig, xp):
    """What the network reads of raw c (..., 39): the columns of the config's conditioning mode, and with
    command_error_input also the command minus the body velocity it commands (v_x, v_y, ω_z)."""
    out = cond[..., network_columns(config.conditioning)]
    if config.command_error_input:
        out = xp.concatenate([out, command_error(cond, xp)], axis=-1)
    return out


def command_error(cond, xp):
    """(command − body velocity) (..., 3) from raw c: v_x, v_y against the body linear velocity, ω_z against the yaw rate."""
    velocity = xp.concatenate([cond[..., COND_SLICES["linvel"]][..., :2], cond[..., COND_SLICES["angvel"]][..., 2:]], axis=-1)
    return cond[..., COND_SLICES["command"]] - velocity


def tree_is_finite(tree) -> jnp.ndarray:
    """True where every leaf of a pytree is finite."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]
    return jnp.all(jnp.stack(leaves))
