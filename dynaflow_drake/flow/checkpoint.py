"""Self-describing checkpoints: a directory with checkpoint.json and msgpack weight files.

checkpoint.json holds the training config, the robot conventions and model hash, both
normalizers, the dataset hash, the step and the sha256 of every weight file; it is written
last, so a checkpoint without it (or with a file whose hash differs) is refused. Weights are
msgpack (flax.serialization): loading never unpickles or executes anything from the file.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
from pathlib import Path

import flax.serialization
import jax
import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import remove_temporaries, write_bytes_atomic, write_json_atomic

FORMAT_VERSION = 1
FLOW_KIND = "dynaflow_flow_model"  # manifest `kind` of a flow model (the inverse-dynamics baseline has its own)
MANIFEST = "checkpoint.json"
WEIGHTS = "weights.msgpack"  # {"ema_params": ...}: what a planner needs
TRAIN_STATE = "train_state.msgpack"  # {"params", "ema_params", "opt_state"}: what --resume needs
SHARD_BYTES = 15 * 2**20  # files are split into shards NAME.STEP.000, NAME.STEP.001, ... of at most this size


@dataclasses.dataclass
class Checkpoint:
    """A loaded checkpoint: its manifest and the EMA parameters (and training state if present)."""

    path: Path
    meta: dict
    ema_params: dict
    train_state: bytes | None = None


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def save_checkpoint(path: Path, meta: dict, ema_params, train_state=None) -> None:
    """Write weights (and the optional training state), then the manifest, then drop older shards.

    Shard names carry the step, so until the new manifest replaces the old one atomically, the
    old manifest and its shards stay intact: a crash never leaves a half-written checkpoint (only the
    temporary file of the write it interrupted, and shards of a step with no manifest: both deleted here
    by the next save).
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    blobs = {WEIGHTS: flax.serialization.to_bytes({"ema_params": jax.device_get(ema_params)})}
    if train_state is not None:
        blobs[TRAIN_STATE] = flax.serialization.to_bytes(jax.device_get(train_state))
    files = {}
    for name, data in blobs.items():
        for i in range(0, max(len(data), 1), SHARD_BYTES):
            shard = f"{name}.{meta['step']:08d}.{i // SHARD_BYTES:03d}"
            write_bytes_atomic(path / shard, data[i : i + SHARD_BYTES])
            files[shard] = _sha256(data[i : i + SHARD_BYTES])
    manifest = {
        **meta,
        "format_version": FORMAT_VERSION,
        "files": files,
        "saved_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    write_json_atomic(path / MANIFEST, manifest)
    for stale in path.glob("*.msgpack.*"):
        if stale.name not in files:
            stale.unlink()
    remove_temporaries(path)  # of writes a killed run began


def read_manifest(path: Path) -> dict:
    """The manifest of a checkpoint directory, with clear errors for a missing or unreadable one."""
    path = Path(path)
    manifest = path / MANIFEST
    if not manifest.is_file():
        raise UserInputError(f"{path}: not a checkpoint (no {MANIFEST})")
    try:
        meta = json.loads(manifest.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserInputError(f"{manifest}: corrupted manifest ({e})") from None
    if not isinstance(meta, dict):
        raise UserInputError(f"{manifest}: corrupted manifest (expected a JSON object, got {type(meta).__name__})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise UserInputError(f"{manifest}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
    for key in ("train_config", "conventions", "model_hash", "state_normalizer", "cond_normalizer", "step", "files"):
        if key not in meta:
            raise UserInputError(f"{manifest}: missing key {key!r}")
    return meta


def _read_verified(path: Path, name: str, meta: dict) -> bytes:
    """The concatenated, hash-checked shards of `name`."""
    shards = sorted(f for f in meta["files"] if f.split(".msgpack.")[0] + ".msgpack" == name)
    if not shards:
        raise UserInputError(f"{path}: the manifest lists no {name} shards")
    parts = []
    for shard in shards:
        file = path / shard
        if not file.is_file():
            raise UserInputError(f"{path}: missing weight file {shard}")
        data = file.read_bytes()
        if _sha256(data) != meta["files"][shard]:
            raise UserInputError(f"{file}: sha256 does not match {MANIFEST} (corrupted or replaced file)")
        parts.append(data)
    return b"".join(parts)


def load_checkpoint(path: Path, with_train_state: bool = False) -> Checkpoint:
    """Load a checkpoint (EMA weights; optionally the training state bytes for resume)."""
    path = Path(path)
    meta = read_manifest(path)
    try:
        weights = flax.serialization.msgpack_restore(_read_verified(path, WEIGHTS, meta))
    except UserInputError:
        raise
    except Exception as e:  # msgpack decoding errors come in several types
        raise UserInputError(f"{path / WEIGHTS}: unreadable weights ({type(e).__name__})") from None
    state = _read_verified(path, TRAIN_STATE, meta) if with_train_state else None
    return Checkpoint(path, meta, weights["ema_params"], state)


def check_params_match(params, template, source: str) -> None:
    """Refuse parameters whose tree structure or shapes differ from the model's."""
    flat_p = {jax.tree_util.keystr(k): np.shape(v) for k, v in jax.tree_util.tree_leaves_with_path(params)}
    flat_t = {jax.tree_util.keystr(k): np.shape(v) for k, v in jax.tree_util.tree_leaves_with_path(template)}
    if flat_p.keys() != flat_t.keys():
        missing = sorted(flat_t.keys() - flat_p.keys())[:3]
        extra = sorted(flat_p.keys() - flat_t.keys())[:3]
        raise UserInputError(f"{source}: parameters do not match the model config (missing {missing}, unexpected {extra})")
    for k, shape in flat_t.items():
        if flat_p[k] != shape:
            raise UserInputError(f"{source}: parameter {k} has shape {flat_p[k]}, the model config expects {shape}")


def export_weights(src: Path, dst: Path) -> None:
    """Copy a checkpoint without its training state (what ships: manifest + EMA weight shards)."""
    ckpt = load_checkpoint(src)
    meta = {k: v for k, v in ckpt.meta.items() if k not in ("files", "format_version", "saved_at")}
    save_checkpoint(dst, meta, ckpt.ema_params)
