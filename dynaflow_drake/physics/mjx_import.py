"""`mujoco.mjx`, imported without its notice that the optional warp backend is absent.

Importing mujoco.mjx print()s "Failed to import warp: No module named 'warp'" (and the same for
mujoco_warp) to stdout when warp is not installed, which is the normal case and would corrupt the
JSON that commands print. Those two lines are dropped; anything else printed goes to stderr.
Import mjx from here instead of `from mujoco import mjx`.
"""

import contextlib
import io
import re
import sys

_WARP_ABSENT = re.compile(r"Failed to import (mujoco_)?warp: No module named 'warp'")

with contextlib.redirect_stdout(io.StringIO()) as _printed:
    from mujoco import mjx  # noqa: E402
for _line in _printed.getvalue().splitlines():
    if not _WARP_ABSENT.fullmatch(_line):
        print(_line, file=sys.stderr)

__all__ = ["mjx"]
