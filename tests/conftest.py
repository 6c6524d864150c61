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
def mid_stride(cfg, home):
    """A state in motion with the front-right foot in the air: 6 steps of a trot-like swing from home."""
    from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

    u = np.zeros((6, 12))
    u[:, [1, 10]] = 0.8  # FR and RL thighs forward
    u[:, [2, 11]] = -0.8  # and their calves folded: the diagonal pair lifts
    x = MujocoRollout(cfg).rollout(home, u)[-1]
    return x


@pytest.fixture(scope="session")
def step_edited(cfg):
    """step_edited(edits, x0, u) -> (MujocoGo1Plant's next state, MuJoCo's): one control step of the model edited
    by disturbance `edits`, through the Drake plant and through MuJoCo's position actuators (what MJX steps)."""
    import mujoco

    from dynaflow_drake.disturbances import registry
    from dynaflow_drake.physics.model import load_model
    from dynaflow_drake.robot import state as S
    from dynaflow_drake.systems.mujoco_plant import MujocoGo1Plant

    def step(edits, x0, u):
        m = registry.edit_model(load_model(cfg), edits)
        d = mujoco.MjData(m)
        d.qpos, d.qvel = x0[: S.NQ], x0[S.NQ:]
        d.ctrl = cfg.action_to_target(u)
        mujoco.mj_step(m, d, nstep=cfg.substeps)
        plant = MujocoGo1Plant(cfg, x0, model=registry.edit_model(load_model(cfg), edits))
        context = plant.CreateDefaultContext()
        plant.GetInputPort("action").FixValue(context, u)
        x = plant.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).get_value()[: S.STATE_DIM]
        return x, np.concatenate([d.qpos, d.qvel])

    return step


@pytest.fixture(scope="session")
def random_action_dataset(cfg, home, tmp_path_factory):
    """8 standing-and-shifting trajectories of 40 steps (smoothed random actions from home, rolled out in MuJoCo C),
    saved as a dataset file: (path, Dataset). The evaluation and baseline tests share it."""
    from dynaflow_drake.data.dataset import Dataset, make_meta, save_dataset
    from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

    n_traj, steps = 8, 40
    rng = np.random.default_rng(0)
    U = np.clip(np.cumsum(rng.normal(0, 0.03, (n_traj, steps, 12)), axis=1), -1, 1)
    roll = MujocoRollout(cfg)
    X = np.stack([np.concatenate([home[None], roll.rollout(home, u)[:-1]]) for u in U])
    assert X[..., 2].min() > cfg.fail_height_tracking  # none falls: the held-out split keeps them all
    ds = Dataset(X.astype(np.float32), np.zeros((n_traj, steps, 3), np.float32), np.zeros((n_traj, steps), np.int32),
                 U.astype(np.float32), make_meta(cfg, seed=0, source="test", expert="random actions", precision="float64",
                                                 created_at="2026-01-01T00:00:00Z"))
    path = tmp_path_factory.mktemp("random_action_data") / "tiny.npz"
    save_dataset(path, ds)
    return path, ds


@pytest.fixture(scope="session")
def arrays(cfg, random_action_dataset):
    """The random-action dataset as training arrays, for tiny training runs: tests that train the same tiny setup
    on them share one traced update (flow/train.py)."""
    from dynaflow_drake.flow import batches

    _, ds = random_action_dataset
    return batches.device_arrays(ds, np.arange(len(ds.states)), cfg.horizon)
