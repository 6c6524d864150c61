"""Files: atomic writes (a reader never sees a half-written file, a crash leaves the old one), the checks of an
output path made before any work starts, and where a relative path a user names is looked for."""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from pathlib import Path

from dynaflow_drake.errors import UserInputError

REPO_ROOT = Path(__file__).resolve().parents[1]


def check_output_folder(path: Path, key: str = "--out") -> None:
    """Raise UserInputError (before any work) unless `path` is a writable folder or one that can be made."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserInputError(f"{key}: {path} is an existing file, expected a folder (or a path to make one at)")
    _check_writable(path if path.exists() else _existing_ancestor(path), path, key)


def check_output_file(path: Path, key: str = "--out") -> None:
    """Raise UserInputError (before any work) unless a file can be written at `path` (a folder there cannot)."""
    path = Path(path)
    if path.is_dir():
        raise UserInputError(f"{key}: {path} is an existing folder, expected a file name")
    _check_writable(_existing_ancestor(path), path, key)


def _existing_ancestor(path: Path) -> Path:
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    return parent


def _check_writable(folder: Path, path: Path, key: str) -> None:
    if not folder.is_dir():
        raise UserInputError(f"{key}: cannot create {path}: {folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserInputError(f"{key}: cannot write {path}: no write permission in {folder}")


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write data to path via a temporary file in the same folder and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def remove_temporaries(folder: Path, name: str = "*") -> list[Path]:
    """Delete what killed write_bytes_atomic calls left in `folder` (their temporary files, of target `name`, default
    any); returns them. A killed write leaves its target as it was; only this file is half-written."""
    found = sorted(Path(folder).glob(f".{name}.*.tmp")) if Path(folder).is_dir() else []
    for p in found:
        p.unlink(missing_ok=True)
    return found


def png_bytes(fig, dpi: int = 120) -> bytes:
    """Render a matplotlib figure to PNG bytes and close it."""
    import matplotlib.pyplot as plt  # matplotlib: only when a figure is rendered (this module is imported at CLI startup)

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def json_safe(obj):
    """obj with every NaN or infinity replaced by None: JSON has neither (Python would write NaN, Infinity), and
    no file of ours holds one; a value that is not a number is null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def write_json_atomic(path: Path, obj) -> None:
    """json.dump obj (json_safe) to path atomically (indented, trailing newline)."""
    write_bytes_atomic(path, (json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n").encode())


def resolve_path(value: str, key: str, what: str) -> Path:
    """An existing file or folder: absolute, or relative to the current directory, then the repo root."""
    p = Path(value).expanduser()
    candidates = [p] if p.is_absolute() else list(dict.fromkeys([Path.cwd() / p, REPO_ROOT / p]))  # cwd may be the root
    for c in candidates:
        if c.exists():
            return c.resolve()
    tried = " or ".join(str(c) for c in candidates)
    raise UserInputError(f"{key}: {what} not found: {value} (looked for {tried})")


def resolve_checkpoint(value, key: str) -> Path:
    """The checkpoint folder a user named (`key`: where, for the error): the one place a checkpoint path is resolved."""
    return resolve_path(str(value), key, "checkpoint folder")
