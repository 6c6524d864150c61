"""Files: atomic writes (a reader never sees a half-written file, a crash leaves the old one), and where a
relative path a user names is looked for."""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path

from dynaflow_drake.errors import UserInputError

REPO_ROOT = Path(__file__).resolve().parents[1]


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


def write_json_atomic(path: Path, obj) -> None:
    """json.dump obj to path atomically (indented, trailing newline)."""
    write_bytes_atomic(path, (json.dumps(obj, indent=2) + "\n").encode())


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
