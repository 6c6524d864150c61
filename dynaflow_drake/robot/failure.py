"""The failure rule for survival (DESIGN.md): base below a height, or its z-axis tilted past min up-z.

The height depends on the criterion a scenario names: "push" (the paper's push trials) or "tracking".
"""

from __future__ import annotations

from dynaflow_drake.robot.config import Go1Config


def failure_limits(cfg: Go1Config, criterion: str) -> tuple[float, float]:
    """(min base height, min up-z) of criterion "push" or "tracking"; robot.state.failed applies them."""
    heights = {"push": cfg.fail_height_push, "tracking": cfg.fail_height_tracking}
    if criterion not in heights:
        raise ValueError(f"failure criterion: expected one of {list(heights)}, got {criterion!r}")
    return heights[criterion], cfg.fail_min_up_z
