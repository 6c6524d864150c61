"""The planner API for the Drake layer: plan(x0, c, key) -> (states, actions), numpy in and out.

Built from a checkpoint alone, compiled (and warmed up) at construction. Base x/y are shifted
so x0 sits at the origin (as in training) and shifted back in the returned states. The final
rollout of DynaFlow's actions runs in MuJoCo C on a CPU and in MJX on an accelerator
(physics.backend.use_mujoco_c says why).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.data.conditioning import COND_DIM
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.config_schema import quote
from dynaflow_drake.flow.checkpoint import FLOW_KIND, Checkpoint, check_params_match, load_checkpoint
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow import oscillation
from dynaflow_drake.flow.model import FlowModel
from dynaflow_drake.flow.normalizer import Standardizer
from dynaflow_drake.flow.sampler import initial_noise, sample
from dynaflow_drake.physics.backend import use_mujoco_c
from dynaflow_drake.physics.model import keyframe_state, model_hash
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config


ACTION_METHODS = ("dynaflow", "sa")  # the methods whose plans carry actions (what a controller executes)


def model_from_checkpoint(ckpt: Checkpoint) -> FlowModel:
    """Rebuild the FlowModel a checkpoint was trained with; refuse one of another kind or made for another robot model."""
    meta = ckpt.meta
    kind = meta.get("kind", FLOW_KIND)  # manifests from before the key are flow models
    if kind != FLOW_KIND:
        raise UserInputError(f"{ckpt.path}: a checkpoint of kind {quote(repr(kind))}, expected a DynaFlow flow model "
                             f"(kind {FLOW_KIND!r}, made by `dynaflow train`)")
    robot = Go1Config.from_dict(meta["conventions"])
    if model_hash(robot) != meta["model_hash"]:
        raise UserInputError(f"{ckpt.path}: trained on a different Go1 model or conventions (model hash mismatch)")
    model = FlowModel(TrainConfig.from_dict(meta["train_config"], source=str(ckpt.path)), robot,
                      Standardizer.from_dict(meta["state_normalizer"]), Standardizer.from_dict(meta["cond_normalizer"]))
    template = jax.eval_shape(model.init_params, jax.random.PRNGKey(0))
    check_params_match(ckpt.ema_params, template, str(ckpt.path))
    return model


def check_planner_checkpoint(path: Path, methods: tuple = ACTION_METHODS) -> dict:
    """The manifest of a planner checkpoint, checked whole before any work starts: every weight file against its
    sha256, the weights decoded, its kind, robot model and parameter shapes (model_from_checkpoint), and that it
    was trained with one of `methods`."""
    ckpt = load_checkpoint(Path(path))
    model_from_checkpoint(ckpt)
    method = ckpt.meta["train_config"]["method"]
    if method not in methods:
        raise UserInputError(f"{path}: was trained as {method!r}, expected {' or '.join(map(repr, methods))}")
    return ckpt.meta


def check_planner_robot(planner_cfg: Go1Config, horizon: int, cfg: Go1Config, where: str) -> None:
    """Refuse a planner whose robot model/conventions (keyframe aside) or horizon differ from the robot's `cfg`."""
    planner_cfg = dataclasses.replace(planner_cfg, keyframe=cfg.keyframe)
    if model_hash(planner_cfg) != model_hash(cfg):
        diffs = [f.name for f in dataclasses.fields(Go1Config) if getattr(planner_cfg, f.name) != getattr(cfg, f.name)]
        raise UserInputError(f"{where}: the planner's robot model/conventions differ from robot.model "
                             f"(fields: {diffs or ['model file contents']})")
    if horizon != cfg.horizon:
        raise UserInputError(f"{where}: expected horizon {cfg.horizon}, got {horizon}")


def row_noise(model: FlowModel, keys):
    """Z_0 (B, H, flow_dim) with row b drawn from the integer key keys[b]: a batch of B plans whose noise equals B
    single plans' with those keys."""
    return jax.vmap(lambda k: initial_noise(model, jax.random.PRNGKey(k), 1)[0])(keys)


class FlowPlanner:
    """Sampling from a trained model with a fixed batch size; `plan` for one state, `plan_batch` for many, and
    `sample_actions`, the same sampling as a pure JAX function (the batched executor traces it into its loop)."""

    def __init__(self, ckpt: Checkpoint, flow_steps: int = 1, fixed_noise_seed: int | None = None, batch: int = 1,
                 c_rollout: bool | None = None, warm_up: bool = True, oscillation_gain: dict | None = None):
        if flow_steps < 1:
            raise UserInputError(f"flow_steps: expected >= 1, got {flow_steps}")
        self.model = model_from_checkpoint(ckpt)
        self.cfg = self.model.robot
        self.horizon = self.model.horizon
        self.flow_steps = flow_steps
        self.method = self.model.method.name
        self.batch = batch
        self.checkpoint_path = ckpt.path
        # {gait: {leg pair: gain}} -> the per-joint table the sampler scales each plan's actions by (flow.oscillation)
        gains = self._gains = oscillation.gain_table(oscillation_gain or {}, "oscillation_gain")
        self._params = jax.device_put(ckpt.ema_params)
        self._fixed = None if fixed_noise_seed is None else initial_noise(self.model, jax.random.PRNGKey(fixed_noise_seed), batch)
        self._key = jax.random.PRNGKey(0)
        model = self.model
        self._c_rollout = MujocoRollout(self.cfg) if use_mujoco_c(c_rollout) and self.method == "dynaflow" else None
        final = self._c_rollout is None
        self._sample = jax.jit(lambda params, x0, c, z0: sample(model, params, x0, c, z0, flow_steps, final, gains))
        self._row_noise = jax.jit(lambda keys: row_noise(model, keys))
        if warm_up:
            home = keyframe_state(self.cfg)
            self.plan_batch(np.tile(home, (batch, 1)), np.zeros((batch, COND_DIM)))  # compile now, not on the first tick

    @property
    def params(self):
        """The EMA weights on device (an argument of sample_actions)."""
        return self._params

    def sample_actions(self, params, x0, c, keys):
        """Pure JAX: actions (B, H, 12) of plans from x0 (B, 37) float32 with the base xy at the origin and c (B, 39),
        row b's noise from the integer key keys[b] (row_noise), and whether each plan is finite (B,). The last Euler
        step's rollout is skipped (the executor's plant rolls the actions out)."""
        states, actions = sample(self.model, params, x0, c, row_noise(self.model, keys), self.flow_steps, False, self._gains)
        finite = jnp.isfinite(actions).all(axis=(1, 2))
        return actions, finite if states is None else finite & jnp.isfinite(states).all(axis=(1, 2))

    def _noise(self, key, keys):
        if self._fixed is not None:
            return self._fixed
        if keys is not None:
            return self._row_noise(jnp.asarray(np.asarray(keys, np.uint32)))
        if key is None:
            self._key, key = jax.random.split(self._key)
        elif isinstance(key, int):
            key = jax.random.PRNGKey(key)
        return initial_noise(self.model, key, self.batch)

    def plan_batch(self, x0: np.ndarray, c: np.ndarray, key=None, keys=None):
        """x0 (batch, 37), c (batch, 39) -> states (batch, H, 37), actions (batch, H, 12) (None for vanilla).
        Noise: one key for the batch's draw (`key`: an int or PRNGKey; None: the next of the planner's own), or one
        integer key per row (`keys`, see row_noise); a fixed_noise_seed planner always uses its one sample."""
        S.check_state(x0, "x0", batch=True)
        if np.shape(c) != (self.batch, COND_DIM) or np.shape(x0)[0] != self.batch:
            raise UserInputError(f"plan: expected x0 ({self.batch}, 37) and c ({self.batch}, {COND_DIM}), got {np.shape(x0)}, {np.shape(c)}")
        x0_raw = np.asarray(x0, np.float64)
        x0 = x0_raw.astype(np.float32)
        shift = np.zeros_like(x0)
        shift[:, :2] = x0[:, :2]
        states, actions = self._sample(self._params, jnp.asarray(x0 - shift), jnp.asarray(c, jnp.float32), self._noise(key, keys))
        if self._c_rollout is not None:
            actions = np.asarray(actions)
            return self._c_rollout.rollout(x0_raw, actions.astype(np.float64)), actions
        states = np.asarray(states) + shift[:, None, :]
        return states, None if actions is None else np.asarray(actions)

    def plan(self, x0: np.ndarray, c: np.ndarray, key=None):
        """One plan: x0 (37,), c (39,) -> states (H, 37), actions (H, 12)."""
        if self.batch != 1:
            raise UserInputError(f"plan() needs a planner built with batch=1, this one has batch={self.batch}")
        states, actions = self.plan_batch(np.asarray(x0)[None], np.asarray(c)[None], key)
        return states[0], None if actions is None else actions[0]


def load_planner(checkpoint_path, flow_steps: int = 1, fixed_noise_seed: int | None = None, batch: int = 1,
                 c_rollout: bool | None = None, warm_up: bool = True, oscillation_gain: dict | None = None) -> FlowPlanner:
    """A planner from a checkpoint directory, compiled (warm_up) now (c_rollout: final rollout in MuJoCo C; None:
    use_mujoco_c's rule; oscillation_gain: flow.oscillation, for DynaFlow's and SA's actions)."""
    return FlowPlanner(load_checkpoint(Path(checkpoint_path)), flow_steps, fixed_noise_seed, batch, c_rollout, warm_up,
                       oscillation_gain)
