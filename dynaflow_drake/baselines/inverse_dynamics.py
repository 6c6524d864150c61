"""A learned inverse-dynamics model ID(x_t, x_{t+1}) -> u_t (the Guidance and Tracker baselines' model).

An MLP on [x_t without base x/y (Φ is invariant to them), x_{t+1} - x_t], standardized, with a tanh
output: u in (-1, 1)^12. It ships as a checkpoint of dynaflow_drake.flow.checkpoint (manifest written
last, hash-checked msgpack weights under the format's `ema_params` key: no EMA is kept) of kind KIND,
holding its config, the feature normalizer (`state_normalizer`; `cond_normalizer` is null: it has no
conditioning), its held-out error and the robot conventions and model hash of the data it was trained
on, action scale included: its actions mean something only for that robot, so it is refused beside a
flow checkpoint of another.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.checkpoint import check_params_match, load_checkpoint, save_checkpoint
from dynaflow_drake.flow.normalizer import Standardizer
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

KIND = "dynaflow_inverse_dynamics"
FEATURE_DIM = (S.STATE_DIM - 2) + S.STATE_DIM


@dataclasses.dataclass(frozen=True)
class IDConfig:
    """Network size and training run of the inverse-dynamics model (saved in its checkpoint)."""

    hidden: tuple = (512, 512)
    steps: int = 4000
    batch_size: int = 512
    learning_rate: float = 1e-3
    seed: int = 0
    held_out_fraction: float = 0.1  # trajectories held out (dynaflow_drake.data.split), for the held-out error
    feature_std_floor: float = 1e-4

    def __post_init__(self):
        if not self.hidden or min(self.hidden) < 1:
            raise UserInputError(f"hidden: expected one or more layer widths >= 1, got {list(self.hidden)}")
        for name in ("steps", "batch_size"):
            if getattr(self, name) < 1:
                raise UserInputError(f"{name}: expected >= 1, got {getattr(self, name)}")
        if not 0.0 < self.held_out_fraction < 1.0 or self.learning_rate <= 0 or self.feature_std_floor <= 0:
            raise UserInputError(f"held_out_fraction in (0, 1), learning_rate > 0 and feature_std_floor > 0 expected, got "
                                 f"{self.held_out_fraction}, {self.learning_rate}, {self.feature_std_floor}")

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "hidden": list(self.hidden)}

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "IDConfig":
        fields = {f.name for f in dataclasses.fields(cls)}
        if set(d) - fields:
            raise UserInputError(f"{source}: unknown keys {sorted(set(d) - fields)}; expected a subset of {sorted(fields)}")
        return cls(**{**d, **({"hidden": tuple(d["hidden"])} if "hidden" in d else {})})


class MLP(nn.Module):
    """Dense-GELU layers, then a tanh-bounded 12-d action."""

    hidden: tuple

    @nn.compact
    def __call__(self, f):
        for width in self.hidden:
            f = nn.gelu(nn.Dense(width)(f))
        return jnp.tanh(nn.Dense(S.ACTION_DIM)(f))


def features(x, x_next, xp=jnp):
    """[x without base x/y (35), x_next - x (37)] for (..., 37) states."""
    return xp.concatenate([x[..., 2:], x_next - x], axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)
class InverseDynamics:
    """A trained model: u = model(x, x_next) for (..., 37) JAX or numpy arrays (jit- and grad-able)."""

    config: IDConfig
    robot: Go1Config
    feature_norm: Standardizer
    params: dict
    meta: dict = dataclasses.field(default_factory=dict)  # the manifest it was loaded from (held-out error, dataset hash)

    def __call__(self, x, x_next):
        f = self.feature_norm.normalize(features(jnp.asarray(x, jnp.float32), jnp.asarray(x_next, jnp.float32)), jnp)
        return MLP(self.config.hidden).apply(self.params, f)


def init_params(config: IDConfig, key):
    return MLP(config.hidden).init(key, jnp.zeros((1, FEATURE_DIM)))


def save_inverse_dynamics(path: Path, model: InverseDynamics, step: int, extra: dict) -> None:
    """Write the model as a self-describing checkpoint (atomic; the manifest last)."""
    meta = {"kind": KIND, "train_config": model.config.to_dict(), "conventions": model.robot.to_dict(),
            "model_hash": model_hash(model.robot), "state_normalizer": model.feature_norm.to_dict(), "cond_normalizer": None,
            "step": step, "param_count": int(sum(x.size for x in jax.tree_util.tree_leaves(model.params))), **extra}
    save_checkpoint(path, meta, model.params)


def load_inverse_dynamics(path: Path) -> InverseDynamics:
    """Load and check an inverse-dynamics checkpoint (kind, robot model files, parameter shapes)."""
    ckpt = load_checkpoint(Path(path))
    meta = ckpt.meta
    if meta.get("kind") != KIND:
        raise UserInputError(f"{path}: not an inverse-dynamics checkpoint (kind {meta.get('kind')!r}; make one with `dynaflow train-id`)")
    robot = Go1Config.from_dict(meta["conventions"])
    if model_hash(robot) != meta["model_hash"]:
        raise UserInputError(f"{path}: trained on a different Go1 model or conventions (model hash mismatch)")
    config = IDConfig.from_dict(meta["train_config"], source=str(path))
    check_params_match(ckpt.ema_params, jax.eval_shape(lambda k: init_params(config, k), jax.random.PRNGKey(0)), str(path))
    params = jax.tree_util.tree_map(jnp.asarray, ckpt.ema_params)
    return InverseDynamics(config, robot, Standardizer.from_dict(meta["state_normalizer"]), params, meta)


def check_same_robot(model: InverseDynamics, cfg: Go1Config, where: str) -> None:
    """Refuse (one line) an inverse-dynamics model trained for other robot conventions than cfg (e.g. another action scale)."""
    ours = dataclasses.replace(model.robot, keyframe=cfg.keyframe)
    if model_hash(ours) != model_hash(cfg):
        diffs = [f.name for f in dataclasses.fields(Go1Config) if getattr(ours, f.name) != getattr(cfg, f.name)]
        raise UserInputError(f"{where}: the inverse-dynamics model's robot conventions differ from the checkpoint's "
                             f"(fields: {diffs or ['model file contents']}); train one on data of that robot")
