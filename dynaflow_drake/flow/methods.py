"""The generative methods on one DiT backbone: DynaFlow and the Vanilla State Flow and State-Action Flow baselines.

Each method defines the flow variable Z (what is noised and integrated) and the x1-prediction
Ẑ1 = E[Z_1 | Z_t]:
- dynaflow: Z = normalized states (H, 37); the network predicts actions U and Ẑ1 = norm(Φ(x0, U)).
- vanilla:  Z = normalized states; the network predicts Ẑ1 directly.
- sa:       Z = [normalized states, actions] (H, 49); the network predicts both; "SA-State" is its
            state part, "SA-Rollout" is Φ(x0, its actions).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.dit import DiT1D, DiTConfig
from dynaflow_drake.robot import state as S

METHODS = ("dynaflow", "vanilla", "sa")
ACTION_METHODS = ("dynaflow", "sa")  # whose plans carry actions: closed-loop control executes them


@dataclasses.dataclass(frozen=True)
class Method:
    """A method's flow dimensions and whether it needs Φ or ground-truth actions in training."""

    name: str

    def __post_init__(self):
        if self.name not in METHODS:
            raise UserInputError(f"method: expected one of {list(METHODS)}, got {self.name!r}")

    @property
    def flow_dim(self) -> int:
        return S.STATE_DIM + (S.ACTION_DIM if self.name == "sa" else 0)

    @property
    def out_dim(self) -> int:
        return {"dynaflow": S.ACTION_DIM, "vanilla": S.STATE_DIM, "sa": S.STATE_DIM + S.ACTION_DIM}[self.name]

    @property
    def needs_actions(self) -> bool:
        return self.name == "sa"

    def network(self, config: DiTConfig, dtype=jnp.float32) -> DiT1D:
        return DiT1D(config, self.out_dim, bounded=self.name == "dynaflow", dtype=dtype)

    def target(self, X1_norm, U):
        """The data-side Z_1 for training: normalized states (and actions for sa)."""
        return jnp.concatenate([X1_norm, U], axis=-1) if self.name == "sa" else X1_norm

    def predict(self, net_out, x0, rollout, normalize):
        """(Ẑ1, predicted actions or None, raw rolled-out states or None) from the network output.

        rollout(x0 (B,37), U (B,H,12)) -> raw states (B,H,37); normalize(raw states) -> normalized.
        Only dynaflow rolls out: its Ẑ1 is feasible by construction.
        """
        if self.name == "dynaflow":
            X = rollout(x0, net_out)
            return normalize(X), net_out, X
        if self.name == "sa":
            return net_out, jnp.clip(net_out[..., S.STATE_DIM :], -1.0, 1.0), None
        return net_out, None, None
