"""Gradients of a rollout loss with respect to actions: finite in float32, equal to finite differences in float64."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.physics.mjx_rollout import get_physics

H = 16


def _loss(phys, x0, U):
    X = phys.rollout(x0, U)
    return jnp.sum((X[:, 2] - 0.3) ** 2) + jnp.sum(X[:, 19] ** 2) + 0.1 * jnp.sum(X[:, 7:19] ** 2)


@pytest.fixture(scope="module")
def grad_f32(cfg):
    phys = get_physics(cfg)
    return jax.jit(jax.grad(lambda x0, U: _loss(phys, x0, U), argnums=1))


@pytest.mark.slow
@pytest.mark.parametrize("start", ["home", "mid_stride"])
def test_float32_gradients_are_finite_and_nonzero(grad_f32, start, request):
    x0 = jnp.asarray(request.getfixturevalue(start), jnp.float32)
    U = jnp.asarray(np.random.default_rng(2).uniform(-0.5, 0.5, (H, 12)), jnp.float32)
    g = np.asarray(grad_f32(x0, U))
    assert g.shape == (H, 12)
    assert np.all(np.isfinite(g))
    assert np.abs(g).max() > 1e-4


@pytest.mark.slow
def test_float64_gradient_matches_central_differences():
    """Runs in a subprocess: float64 needs jax_enable_x64 before JAX starts."""
    script = Path(__file__).with_name("x64_gradcheck.py")
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for start, rows in result.items():
        for row in rows:
            assert np.isfinite(row["grad"])
            assert abs(row["grad"] - row["fd"]) <= 1e-5 * max(1.0, abs(row["fd"])), (start, row)
