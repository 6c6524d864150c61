"""Experts that produce actions for the dataset generator: the scripted CPG and the trained PPO policy."""

from __future__ import annotations

import functools

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import Go1Config


def get_expert(spec: str, cfg: Go1Config):
    """Resolve "scripted" to the ScriptedExpert and any other string to a trained policy's weights path."""
    if spec == "scripted":
        return _scripted(cfg)
    try:
        from dynaflow_drake.expert.policy import load_expert  # JAX: only when that expert is asked for (the CLI imports this package)
    except ModuleNotFoundError as e:
        if e.name != "dynaflow_drake.expert.policy":
            raise
        raise UserInputError(f"--expert {spec}: trained experts need dynaflow_drake.expert.policy, which is not installed; use --expert scripted") from None
    return load_expert(spec, cfg)


@functools.lru_cache(maxsize=4)
def _scripted(cfg: Go1Config):
    from dynaflow_drake.expert.scripted import ScriptedExpert  # JAX: only when that expert is asked for (the CLI imports this package)

    return ScriptedExpert(cfg)
