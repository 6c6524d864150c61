"""The dataset format (version 1): arrays, metadata, the schema check, atomic save and load, the hash.

A dataset is either one `.npz` file or a directory holding `manifest.json` and chunk files
(`chunk_00000.npz`, ...), as the generator writes it. Arrays (N trajectories of T steps):

    states   (N, T, 37) float32   x_t = qpos || qvel (dynaflow_drake.robot.state)
    commands (N, T, 3)  float32   (v_x, v_y, ω_z) commanded at step t (heading frame)
    gait     (N, T)     int32     index into dynaflow_drake.data.conditioning.GAITS
    actions  (N, T, 12) float32   optional; actions[:, t] applied at states[:, t] gives states[:, t+1]

A single file also holds `meta`: a 1-element string array with the metadata as JSON (so
files load with allow_pickle=False); a directory keeps the metadata in its manifest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from dynaflow_drake.config_schema import quote
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_bytes_atomic, write_json_atomic
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, Go1Config

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
REQUIRED_META = ("format_version", "control_dt", "conventions", "model_hash", "seed", "source", "expert", "precision", "created_at")
# name -> (trailing shape after (N, T), dtype, required)
ARRAYS = {
    "states": ((S.STATE_DIM,), np.float32, True),
    "commands": ((3,), np.float32, True),
    "gait": ((), np.int32, True),
    "actions": ((S.ACTION_DIM,), np.float32, False),
}


@dataclasses.dataclass
class Dataset:
    """State trajectories with their commands, gait ids, optional actions and metadata."""

    states: np.ndarray
    commands: np.ndarray
    gait: np.ndarray
    actions: np.ndarray | None
    meta: dict

    @property
    def n_trajectories(self) -> int:
        return int(self.states.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.states.shape[1])

    def arrays(self) -> dict[str, np.ndarray]:
        """The present arrays by name, in the canonical order of ARRAYS."""
        return {k: getattr(self, k) for k in ARRAYS if getattr(self, k) is not None}

    def subset(self, idx) -> "Dataset":
        """The trajectories idx (same metadata)."""
        idx = np.asarray(idx)
        return Dataset(self.states[idx], self.commands[idx], self.gait[idx],
                       None if self.actions is None else self.actions[idx], dict(self.meta))


def make_meta(cfg: Go1Config, *, seed, source: str, expert: str, precision: str, created_at: str, **extra) -> dict:
    """Metadata with every required key filled from cfg (conventions, control_dt, model hash)."""
    return {"format_version": FORMAT_VERSION, "control_dt": cfg.control_dt, "conventions": cfg.to_dict(),
            "model_hash": model_hash(cfg), "seed": seed, "source": source, "expert": expert,
            "precision": precision, "created_at": created_at, **extra}


def check_arrays(arrays: dict, where: str) -> None:
    """Raise UserInputError naming `where` and the array unless the arrays follow the format."""
    unknown = sorted(set(arrays) - set(ARRAYS) - {"meta"})
    if unknown:
        raise UserInputError(f"{where}: unexpected array(s) {unknown}; expected {list(ARRAYS)} and meta")
    for name, (tail, dtype, required) in ARRAYS.items():
        if name not in arrays:
            if required:
                raise UserInputError(f"{where}: missing array '{name}' (expected shape {_shape_text(tail)} {np.dtype(dtype).name})")
            continue
        a = arrays[name]
        if a.dtype != dtype:
            raise UserInputError(f"{where}: {name}: expected dtype {np.dtype(dtype).name}, got {a.dtype}")
        nt = arrays["states"].shape[:2] if arrays["states"].ndim == 3 else None
        if a.ndim != 2 + len(tail) or a.shape[2:] != tail or (nt is not None and a.shape[:2] != nt):
            want = _shape_text(tail, nt)
            raise UserInputError(f"{where}: {name}: expected shape {want}, got {a.shape}")
    if not np.isfinite(arrays["states"]).all():
        bad = np.unique(np.nonzero(~np.isfinite(arrays["states"]))[0])
        raise UserInputError(f"{where}: states: non-finite values in trajectories {bad[:5].tolist()}")
    gait = arrays["gait"]
    if gait.size and (gait.min() < 0 or gait.max() >= len(GAITS)):
        raise UserInputError(f"{where}: gait: expected ids in [0, {len(GAITS) - 1}] ({list(GAITS)}), got range [{gait.min()}, {gait.max()}]")


def check_meta(meta: dict, where: str, cfg: Go1Config = GO1, check_model: bool = True) -> None:
    """Raise UserInputError unless meta has the required keys, this format version and (if check_model) cfg's model."""
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise UserInputError(f"{where}: meta: missing key(s) {missing}")
    if meta["format_version"] != FORMAT_VERSION:
        raise UserInputError(f"{where}: meta.format_version: expected {FORMAT_VERSION}, got {meta['format_version']!r}")
    if not check_model:
        return
    if meta["control_dt"] != cfg.control_dt:
        raise UserInputError(f"{where}: meta.control_dt: expected {cfg.control_dt} (robot config), got {meta['control_dt']}")
    ours, theirs = cfg.to_dict(), dict(meta["conventions"])
    ours.pop("model_path"), theirs.pop("model_path", None)
    diff = sorted(k for k in set(ours) | set(theirs) if _jsonable(ours.get(k)) != _jsonable(theirs.get(k)))
    if diff:
        k = diff[0]
        raise UserInputError(f"{where}: meta.conventions differ from the robot config in {diff}: "
                             f"{k} is {theirs.get(k)!r} in the data, {ours.get(k)!r} in the config (load with check_model=False to ignore)")

    ours_hash = model_hash(cfg)
    if meta["model_hash"] != ours_hash:
        raise UserInputError(f"{where}: meta.model_hash: expected {ours_hash[:12]}… (model {cfg.to_dict()['model_path']}), "
                             f"got {str(meta['model_hash'])[:12]}…: the data were made with another model (load with check_model=False to ignore)")


def save_dataset(path, ds: Dataset) -> None:
    """Write ds to one .npz file atomically (schema-checked first; meta stored as JSON)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise UserInputError(f"{path}: expected a .npz file name")
    check_arrays(ds.arrays(), str(path))
    check_meta(ds.meta, str(path), check_model=False)
    write_bytes_atomic(path, npz_bytes({**ds.arrays(), "meta": np.array([json.dumps(ds.meta)])}))


def npz_bytes(arrays: dict) -> bytes:
    """The bytes of an uncompressed .npz holding arrays."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a .npz is a zip archive (the second: an empty one)


def read_npz(path: Path, what: str = "dataset") -> dict[str, np.ndarray]:
    """All arrays of an .npz file (allow_pickle=False: nothing in it is ever unpickled), with one-line errors for a
    missing file, a file of another format and a broken archive."""
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"{path}: " + (f"not a {what} file (a folder or a device)" if path.exists() else f"no such {what} file"))
    with open(path, "rb") as f:
        head = f.read(4)
    if head not in ZIP_MAGIC:
        raise UserInputError(f"{path}: not a .npz {what} (a .npz is a zip archive of numpy arrays; this file starts "
                             f"with {quote(repr(head))})")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as e:
        if "pickle" in str(e):  # numpy's own message advises loading with allow_pickle=True: never
            raise UserInputError(f"{path}: an array holds Python objects (pickled data), which are never loaded; "
                                 f"expected a .npz {what} of numeric arrays") from None
        raise UserInputError(f"{path}: not a readable .npz {what} ({quote(e)})") from None
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise UserInputError(f"{path}: not a readable .npz {what} ({quote(e)})") from None


def load_dataset(path, cfg: Go1Config = GO1, check_model: bool = True) -> Dataset:
    """Load a dataset file or chunk directory and check its schema (and model/conventions if check_model)."""
    path = Path(path)
    if path.is_dir():
        return _load_directory(path, cfg, check_model)
    arrays = read_npz(path)
    if "meta" not in arrays:
        raise UserInputError(f"{path}: missing array 'meta' (the metadata as a JSON string): a plain .npz of states? "
                             f"convert it first: dynaflow data convert {path} --out CONVERTED.npz --gait trot --command mean")
    meta = _parse_meta(arrays.pop("meta"), path)
    check_arrays(arrays, str(path))
    check_meta(meta, str(path), _state_only_robot(cfg, meta) if "actions" not in arrays else cfg, check_model)
    return Dataset(arrays["states"], arrays["commands"], arrays["gait"], arrays.get("actions"), meta)


def _state_only_robot(cfg: Go1Config, meta: dict) -> Go1Config:
    """cfg with the data's action scale: a file without actions (a retargeted clip) fits a robot of any action scale."""
    scale = meta.get("conventions", {}).get("action_scale") if isinstance(meta.get("conventions"), dict) else None
    try:
        return cfg.with_action_scale(scale) if scale is not None else cfg
    except UserInputError:
        return cfg  # a malformed scale: check_meta names it


def read_manifest(directory: Path) -> dict:
    """The manifest of a chunk directory, with clear errors."""
    path = directory / MANIFEST
    if not path.is_file():
        raise UserInputError(f"{directory}: not a dataset directory (no {MANIFEST})")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise UserInputError(f"{path}: invalid JSON ({e})") from None
    for key in ("meta", "chunks", "n_trajectories", "n_steps", "complete"):
        if key not in manifest:
            raise UserInputError(f"{path}: missing key '{key}'")
    return manifest


def write_manifest(directory: Path, manifest: dict) -> None:
    """Write the manifest of a chunk directory atomically."""
    write_json_atomic(directory / MANIFEST, manifest)


def chunk_name(index: int) -> str:
    """File name of chunk `index` in a dataset directory."""
    return f"chunk_{index:05d}.npz"


def _load_directory(directory: Path, cfg: Go1Config, check_model: bool) -> Dataset:
    manifest = read_manifest(directory)
    where = str(directory / MANIFEST)
    if not manifest["complete"]:
        raise UserInputError(f"{where}: the dataset is incomplete ({len(manifest['chunks'])} chunks written); "
                             "rerun the same `dynaflow data generate` command to finish it")
    check_meta(manifest["meta"], where, cfg, check_model)
    n, t = manifest["n_trajectories"], manifest["n_steps"]
    out: dict[str, np.ndarray] = {}
    row = 0
    for entry in manifest["chunks"]:
        chunk = read_npz(directory / entry["file"])
        check_arrays(chunk, str(directory / entry["file"]))
        if not out:
            out = {k: np.empty((n, *a.shape[1:]), a.dtype) for k, a in chunk.items()}
        if set(chunk) != set(out) or chunk["states"].shape[1] != t:
            raise UserInputError(f"{directory / entry['file']}: arrays {sorted(chunk)} with T={chunk['states'].shape[1]} "
                                 f"do not match the other chunks ({sorted(out)}, T={t})")
        k = chunk["states"].shape[0]
        for name, a in chunk.items():
            out[name][row:row + k] = a
        row += k
    if row != n:
        raise UserInputError(f"{where}: n_trajectories is {n} but the chunks hold {row}")
    return Dataset(out["states"], out["commands"], out["gait"], out.get("actions"), manifest["meta"])


def dataset_hash(path_or_ds) -> str:
    """sha256 over the arrays (names, dtypes, shapes, bytes; not the metadata) of a dataset or a dataset path."""
    ds = path_or_ds if isinstance(path_or_ds, Dataset) else load_dataset(path_or_ds, check_model=False)
    h = hashlib.sha256()
    for name, a in ds.arrays().items():
        a = np.ascontiguousarray(a)
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _parse_meta(raw: np.ndarray, path: Path) -> dict:
    if raw.shape != (1,) or raw.dtype.kind != "U":
        raise UserInputError(f"{path}: meta: expected a 1-element string array holding JSON, got {raw.dtype} {raw.shape}")
    try:
        meta = json.loads(str(raw[0]))
    except json.JSONDecodeError as e:
        raise UserInputError(f"{path}: meta: invalid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise UserInputError(f"{path}: meta: expected a JSON object, got {type(meta).__name__}")
    return meta


def _shape_text(tail: tuple, nt: tuple | None = None) -> str:
    lead = ("N", "T") if nt is None else nt
    return "(" + ", ".join(str(d) for d in (*lead, *tail)) + ")"


def _jsonable(v):
    return json.loads(json.dumps(v))
