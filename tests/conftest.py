"""Shared test setup: JAX's persistent compilation cache and small shared fixtures."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")

import numpy as np
import pytest

from dynaflow_drake.jax_setup import enable_compilation_cache

enable_compilation_cache()


@pytest.fixture(scope="session")
def cfg():
    from dynaflow_drake.robot.config import GO1

    return GO1


@pytest.fixture(scope="session")
def home(cfg):
    from dynaflow_drake.physics.model import keyframe_state

    return keyframe_state(cfg)


@pytest.fixture(scope="session")
def arrays(cfg):
    """Synthetic training arrays (the `dynaflow bench train` ones) for tiny training runs."""
    from dynaflow_drake.flow.bench import _synthetic_arrays

    return _synthetic_arrays(cfg)


@pytest.fixture(scope="session")
def mid_stride(cfg, home):
    """A state in motion with the front-right foot in the air: 6 steps of a trot-like swing from home."""
    from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

    u = np.zeros((6, 12))
    u[:, [1, 10]] = 0.8  # FR and RL thighs forward
    u[:, [2, 11]] = -0.8  # and their calves folded: the diagonal pair lifts
    x = MujocoRollout(cfg).rollout(home, u)[-1]
    return x
