"""What a resumable PPO run keeps between runs: brax's full params and the run's progress (no pickle).

`train_state.npz` holds every array leaf of brax's (normalizer, policy, value) params (arrays p<i>, in the
order of `index`, the leaves' tree paths) and `progress`, a JSON string (settings, env steps, wall and CPU time so far, segments run). A fine-tune
starts from a shipped policy file instead: its policy MLP and observation statistics, a fresh value network.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import jax
import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert.policy import PolicyWeights
from dynaflow_drake.io import write_bytes_atomic

TRAIN_STATE = "train_state.npz"


def _leaves(params):
    return [(jax.tree_util.keystr(path), leaf) for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]]


def _fill(template, values: dict, source: str):
    """template's tree with each array leaf replaced by values[path] (same shape); other leaves kept."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = []
    for path, leaf in paths:
        key = jax.tree_util.keystr(path)
        if not hasattr(leaf, "shape"):
            leaves.append(leaf)
            continue
        if key not in values:
            raise UserInputError(f"{source}: missing parameter {key}")
        value = np.asarray(values[key])
        if value.shape != leaf.shape:
            raise UserInputError(f"{source}: parameter {key} has shape {value.shape}, the network needs {leaf.shape}")
        leaves.append(jax.numpy.asarray(value, leaf.dtype))
    return jax.tree_util.tree_unflatten(treedef, leaves)


def save_state(path: Path, params, progress: dict) -> None:
    """Write brax params (normalizer, policy, value) and the progress dict atomically."""
    leaves = [(key, leaf) for key, leaf in _leaves(params) if hasattr(leaf, "shape")]
    arrays = {f"p{i}": np.asarray(leaf) for i, (_, leaf) in enumerate(leaves)}
    arrays["index"] = np.asarray(json.dumps([key for key, _ in leaves]))
    arrays["progress"] = np.asarray(json.dumps(progress, sort_keys=True))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(Path(path), buf.getvalue())


def load_state(path: Path, template) -> tuple[object, dict]:
    """(params shaped like template, progress) from a file written by save_state."""
    try:
        with np.load(path, allow_pickle=False) as z:
            index = json.loads(str(z["index"]))
            names = sorted((n for n in z.files if n[0] == "p" and n[1:].isdigit()), key=lambda n: int(n[1:]))
            values = {key: z[name] for key, name in zip(index, names, strict=True)}  # arrays p<i> in the order of index
            progress = json.loads(str(z["progress"]))
    except (OSError, ValueError, KeyError) as e:
        raise UserInputError(f"{path}: not a readable training state ({e})") from None
    return _fill(template, values, str(path)), progress


def params_from_policy(template, weights: PolicyWeights, count: int, source: str):
    """brax params for a fine-tune: the policy MLP and observation statistics of a policy file, weighted as
    `count` samples; the privileged observation's extra entries start at mean 0, std 1; the value net as in template."""
    normalizer, policy, value = template
    layers = {f"['params']['hidden_{i}']['{name}']": a for i, (k, b) in enumerate(zip(weights.kernels, weights.biases))
              for name, a in (("kernel", k), ("bias", b))}
    if len(weights.kernels) != len(policy["params"]):
        raise UserInputError(f"{source}: {len(weights.kernels)} policy layers, the network has {len(policy['params'])}")
    policy = _fill(policy, layers, source)
    n, stats = len(weights.obs_mean), {}
    first = {"mean": weights.obs_mean, "std": weights.obs_std, "summed_variance": weights.obs_std**2 * count}
    for field, head in first.items():
        for obs_key, leaf in getattr(normalizer, field).items():
            a = np.zeros(leaf.shape) if field == "mean" else np.full(leaf.shape, count if field == "summed_variance" else 1.0)
            a[:n] = head
            stats[f".{field}['{obs_key}']"] = a
    stats[".count.hi"], stats[".count.lo"] = np.uint32(count >> 32), np.uint32(count & 0xFFFFFFFF)
    return _fill(normalizer, stats, source), policy, value
