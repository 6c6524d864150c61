"""Train the inverse-dynamics MLP on the transitions (x_t, x_{t+1}, u_t) of a dataset with actions.

Trajectories are split as the flow trainer splits them (dynaflow_drake.data.split, fallen ones left
out); the model regresses u_t (mean squared error, Adam) on uniformly drawn training transitions. The
held-out error, recorded in the checkpoint, is measured on every held-out transition: the action
error, and the one-step state residual |f(x_t, ID(x_t, x_{t+1})) - x_{t+1}| (Φ's f, raw 37-d norm, the
SAE's) on up to RESIDUAL_ROWS of them beside the same residual at the recorded action (the data's floor).
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm import tqdm

from dynaflow_drake.baselines.inverse_dynamics import MLP, IDConfig, InverseDynamics, features, init_params, save_inverse_dynamics
from dynaflow_drake.baselines.stepper import OneStep
from dynaflow_drake.data.action_scale import rescale_actions
from dynaflow_drake.data.dataset import dataset_hash, load_dataset
from dynaflow_drake.data.split import split_by_trajectory
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.checkpoint import MANIFEST
from dynaflow_drake.flow.normalizer import Standardizer
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot.config import Go1Config

RESIDUAL_ROWS = 4096
EVAL_BATCH = 8192


def transitions(ds, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_t, x_{t+1}, u_t) of trajectories idx, flattened: (M, 37), (M, 37), (M, 12) float32."""
    states, actions = ds.states[idx], ds.actions[idx]
    return (states[:, :-1].reshape(-1, states.shape[-1]), states[:, 1:].reshape(-1, states.shape[-1]),
            actions[:, :-1].reshape(-1, actions.shape[-1]))


def dataset_robot(ds, where: str) -> Go1Config:
    """The robot conventions a dataset was made with (its meta), checked against the model files."""
    robot = Go1Config.from_dict(ds.meta["conventions"])
    if model_hash(robot) != ds.meta["model_hash"]:
        raise UserInputError(f"{where}: meta.model_hash does not match its conventions with the model files here "
                             "(the data were made with another Go1 model)")
    return robot


def train_inverse_dynamics(dataset_path: Path, config: IDConfig, out: Path, progress: bool = True, action_scale: str | None = None) -> dict:
    """Train, measure the held-out error, save the checkpoint into `out`; returns the manifest's `held_out` block.
    `action_scale`: a name of ACTION_SCALES to re-express the data's actions in first (the model is then for that
    scale, e.g. beside flow checkpoints trained with it)."""
    out = Path(out)
    if (out / MANIFEST).exists():
        raise UserInputError(f"{out}: already holds a checkpoint; choose another --out")
    ds = load_dataset(dataset_path, check_model=False)
    if ds.actions is None:
        raise UserInputError(f"{dataset_path}: the inverse-dynamics model needs actions; this dataset is state-only")
    robot = dataset_robot(ds, str(dataset_path))
    if action_scale is not None:
        ds, robot = rescale_actions(ds, robot, action_scale, str(dataset_path))
    train_idx, held_idx = split_by_trajectory(ds, config.held_out_fraction, config.seed, cfg=robot)
    if held_idx.size == 0:
        raise UserInputError(f"{dataset_path}: held_out_fraction {config.held_out_fraction} holds out no trajectory "
                             f"of {ds.n_trajectories}; the held-out error needs at least one")
    x, xn, u = transitions(ds, train_idx)
    norm = Standardizer.fit(features(x, xn, np), floor=config.feature_std_floor)
    t0 = time.perf_counter()
    params, loss = _fit(config, norm, x, xn, u, progress)
    model = InverseDynamics(config, robot, norm, params)
    held = held_out_error(model, *transitions(ds, held_idx), seed=config.seed)
    held.update(trajectories=int(held_idx.size), train_trajectories=int(train_idx.size), train_transitions=int(x.shape[0]),
                final_train_loss=loss, train_seconds=time.perf_counter() - t0)
    save_inverse_dynamics(out, model, config.steps, {"dataset": str(dataset_path), "dataset_hash": dataset_hash(ds), "held_out": held})
    return held


def _fit(config: IDConfig, norm: Standardizer, x, xn, u, progress: bool):
    """Adam on the mean squared action error; returns the parameters and the mean loss of the last 100 steps."""
    feats = jnp.asarray(norm.normalize(features(x, xn, np), np), jnp.float32)
    target = jnp.asarray(u, jnp.float32)
    net = MLP(config.hidden)
    optimizer = optax.adam(config.learning_rate)
    key = jax.random.PRNGKey(config.seed)
    params = init_params(config, key)
    opt_state = optimizer.init(params)

    @jax.jit
    def update(params, opt_state, key, feats, target):  # the data as arguments, not compile-time constants
        idx = jax.random.randint(key, (config.batch_size,), 0, feats.shape[0])
        loss, grads = jax.value_and_grad(lambda p: jnp.mean((net.apply(p, feats[idx]) - target[idx]) ** 2))(params)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    losses = []
    for step in tqdm(range(config.steps), desc="train inverse dynamics", unit="step", disable=not progress):
        params, opt_state, loss = update(params, opt_state, jax.random.fold_in(key, step + 1), feats, target)
        losses.append(loss)
    return params, float(np.mean(jax.device_get(losses[-100:])))


def held_out_error(model: InverseDynamics, x, xn, u, seed: int = 0) -> dict:
    """Action error on all (x, xn, u) rows and the one-step state residual of ID's action on up to RESIDUAL_ROWS."""
    predict = jax.jit(model.__call__)
    pred = np.concatenate([np.asarray(predict(x[i:i + EVAL_BATCH], xn[i:i + EVAL_BATCH])) for i in range(0, len(x), EVAL_BATCH)])
    err = pred - u
    rows = np.sort(np.random.default_rng(seed).permutation(len(x))[:RESIDUAL_ROWS])
    step = OneStep(model.robot)
    resid = np.linalg.norm(step(x[rows], pred[rows]) - xn[rows], axis=-1)
    floor = np.linalg.norm(step(x[rows], u[rows]) - xn[rows], axis=-1)
    stats = lambda v: {"mean": float(v.mean()), "median": float(np.median(v)), "p90": float(np.percentile(v, 90))}
    return {"transitions": int(len(x)), "action_rmse": float(np.sqrt(np.mean(err ** 2))), "action_mae": float(np.abs(err).mean()),
            "action_rmse_per_joint": np.sqrt(np.mean(err ** 2, axis=0)).round(5).tolist(),
            "one_step_residual": {"rows": int(rows.size), "f": f"Φ's one-step f ({step.backend})", "with_id_action": stats(resid),
                                  "with_recorded_action": stats(floor)}}
