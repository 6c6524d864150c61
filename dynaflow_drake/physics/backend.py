"""Which implementation of Φ runs its forward-only evaluations: MuJoCo C or MJX."""

from __future__ import annotations

import jax


def use_mujoco_c(override: bool | None = None) -> bool:
    """Whether Φ's forward-only evaluations run in MuJoCo C rather than MJX: a DynaFlow plan's final
    rollout (flow.planner), the evaluation's Φ (eval.methods.phi), the baselines' one-step f
    (baselines.stepper). The rule: MuJoCo C (float64, on the CPU) when JAX's default backend is the CPU,
    MJX (float32, batched, on the device) on an accelerator. Why: on a CPU MuJoCo C rolls a 16-step
    plan out in ~1 ms against ~3 ms of MJX, and in float64; on an accelerator the plan stays on the
    device and a batch costs about what one plan does. `override` True/False forces a side."""
    return jax.default_backend() == "cpu" if override is None else override
