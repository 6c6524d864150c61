"""The trained expert as a plain-JAX policy (no brax): the policy-file format and the Expert contract.

A policy file (`expert_policy.npz`, no pickle) holds the policy MLP (`kernel_i`, `bias_i`), the
observation normalizer (`obs_mean`, `obs_std`) and `meta`, a JSON string with the format version, the
observation layout, the ExpertSpec (gaits, clock, command ranges), the Go1 conventions it was trained
on and the training metadata. The action is tanh of the first 12 MLP outputs (the mode of brax's
tanh-normal policy), so it lies in [-1, 1]^12.
"""

from __future__ import annotations

import dataclasses
import io
import json
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.config_schema import quote
from dynaflow_drake.data.dataset import read_npz
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert import observations as O
from dynaflow_drake.io import write_bytes_atomic
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

FORMAT = "dynaflow_expert_policy"
FORMAT_VERSION = 1
POLICY_FILE = "expert_policy.npz"
ACTIVATIONS = {"swish": jax.nn.swish, "elu": jax.nn.elu, "relu": jax.nn.relu, "tanh": jnp.tanh}


@dataclasses.dataclass(frozen=True)
class PolicyWeights:
    """Policy MLP layers, observation normalizer and metadata, as numpy arrays."""

    kernels: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    obs_mean: np.ndarray
    obs_std: np.ndarray
    meta: dict


def save_policy(path: Path, weights: PolicyWeights) -> None:
    """Write a policy file atomically (npz without pickle)."""
    arrays = {"obs_mean": np.asarray(weights.obs_mean, np.float32), "obs_std": np.asarray(weights.obs_std, np.float32)}
    for i, (k, b) in enumerate(zip(weights.kernels, weights.biases)):
        arrays[f"kernel_{i}"] = np.asarray(k, np.float32)
        arrays[f"bias_{i}"] = np.asarray(b, np.float32)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "num_layers": len(weights.kernels), **weights.meta}
    arrays["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(Path(path), buf.getvalue())


def read_policy(path: Path) -> PolicyWeights:
    """Read and check a policy file; problems raise UserInputError naming the file."""
    path = Path(path)
    if path.is_dir():
        path = path / POLICY_FILE
    if not path.is_file():
        raise UserInputError(f"{path}: expert policy file not found (expected {POLICY_FILE} written by `dynaflow expert train`)")
    arrays = read_npz(path, "expert policy")
    if "meta" not in arrays:
        raise UserInputError(f"{path}: missing key 'meta' (expected a {FORMAT} file)")
    try:
        meta = json.loads(str(arrays["meta"]))
    except json.JSONDecodeError as e:
        raise UserInputError(f"{path}: meta: invalid JSON ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        got = f"{meta.get('format')!r} v{meta.get('format_version')}" if isinstance(meta, dict) else type(meta).__name__
        raise UserInputError(f"{path}: meta.format/format_version: expected {FORMAT!r} v{FORMAT_VERSION}, got {quote(got)}")
    n = meta["num_layers"]
    missing = [k for k in ["obs_mean", "obs_std"] + [f"{p}_{i}" for i in range(n) for p in ("kernel", "bias")] if k not in arrays]
    if missing:
        raise UserInputError(f"{path}: missing arrays {missing}")
    return PolicyWeights(
        kernels=tuple(arrays[f"kernel_{i}"] for i in range(n)),
        biases=tuple(arrays[f"bias_{i}"] for i in range(n)),
        obs_mean=arrays["obs_mean"], obs_std=arrays["obs_std"], meta=meta,
    )


def mlp_action(params: dict, obs, activation):
    """Deterministic policy action: tanh of the MLP's mean head on the normalized observation."""
    h = (obs - params["obs_mean"]) / params["obs_std"]
    n = len(params["kernels"])
    for i, (k, b) in enumerate(zip(params["kernels"], params["biases"])):
        h = h @ k + b
        if i < n - 1:
            h = activation(h)
    return jnp.tanh(h[..., : S.ACTION_DIM])


class TrainedExpert:
    """The Expert contract (docs/CONTRACTS.md) for a trained policy; carry = gait-clock phase and last action."""

    def __init__(self, weights: PolicyWeights, cfg: Go1Config, source: str = "policy"):
        meta = weights.meta
        self.cfg = cfg
        self.spec = O.ExpertSpec.from_dict(meta["spec"], source=f"{source}: meta.spec")
        self.name = f"ppo:{Path(source).name}"
        self.source = source
        self.gaits = self.spec.gaits
        self.gait_ids = O.supported_gait_ids(self.spec)
        self.command_range = (self.spec.command_low, self.spec.command_high)
        self.meta = meta
        if meta.get("activation") not in ACTIVATIONS:
            raise UserInputError(f"{source}: meta.activation: expected one of {sorted(ACTIVATIONS)}, got {meta.get('activation')!r}")
        self._activation = ACTIVATIONS[meta["activation"]]
        obs_dim = self.spec.obs_dim
        if weights.kernels[0].shape[0] != obs_dim or weights.obs_mean.shape != (obs_dim,):
            raise UserInputError(f"{source}: policy input size {weights.kernels[0].shape[0]} does not match the "
                                 f"observation layout of its spec ({obs_dim})")
        if weights.kernels[-1].shape[1] < S.ACTION_DIM:
            raise UserInputError(f"{source}: policy output size {weights.kernels[-1].shape[1]}, expected >= {S.ACTION_DIM}")
        self.params = {
            "kernels": tuple(jnp.asarray(k) for k in weights.kernels),
            "biases": tuple(jnp.asarray(b) for b in weights.biases),
            "obs_mean": jnp.asarray(weights.obs_mean), "obs_std": jnp.asarray(weights.obs_std),
        }

    def init_carry(self, key, batch: int) -> dict:
        """Random clock phases and zero last actions for a batch."""
        return {"phase": jax.random.uniform(key, (batch,)), "last_action": jnp.zeros((batch, S.ACTION_DIM))}

    def act(self, carry: dict, x, command, gait):
        """(carry, x (B,37), command (B,3), gait (B,) int32) -> (carry, u (B,12) in [-1, 1]); advances the clock."""
        idx = O.gait_index(self.spec, gait)
        obs = O.observation(self.spec, self.cfg, x, command, idx, carry["phase"], carry["last_action"])
        dtype = self.params["obs_mean"].dtype
        u = mlp_action(self.params, obs.astype(dtype), self._activation).astype(x.dtype)
        phase = O.advance_phase(self.spec, carry["phase"], idx, self.cfg.control_dt)
        return {"phase": phase.astype(carry["phase"].dtype), "last_action": u.astype(carry["last_action"].dtype)}, u


def check_conventions(meta: dict, cfg: Go1Config, source: str) -> None:
    """Raise if the policy was trained on other Go1 conventions; warn if only the model files changed."""
    trained = Go1Config.from_dict(meta["go1_config"])
    if trained.conventions_json() != cfg.conventions_json():
        raise UserInputError(f"{source}: meta.go1_config: the policy was trained with other Go1 conventions than the "
                             "current config (action map, gains, rates); retrain it or use the matching config")
    if meta.get("model_hash") != model_hash(cfg):
        warnings.warn(f"{source}: the Go1 model files differ from those the policy was trained on (model_hash)", stacklevel=3)


def load_expert(path, cfg: Go1Config) -> TrainedExpert:
    """Load a trained policy file (or a folder holding expert_policy.npz) as an Expert; no brax needed."""
    weights = read_policy(Path(path))
    check_conventions(weights.meta, cfg, str(path))
    return TrainedExpert(weights, cfg, source=str(path))
