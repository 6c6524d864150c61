"""TRE: zero for identical trajectories, the mean squared raw-state difference, reproducible for a noise seed."""

import jax
import numpy as np
import pytest

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval.tre import speed_bias, tre, tre_by_group
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.methods import METHODS
from dynaflow_drake.flow.model import FlowModel
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.flow.sampler import initial_noise
from dynaflow_drake.flow.train import Trainer, run_loop
from dynaflow_drake.robot import state as S

# A large learning rate so two steps move the zero-initialized output layer enough for plans to depend on the noise.
TINY_VANILLA = {"method": "vanilla", "model": "small", "batch_size": 8, "steps": 2, "log_every": 1, "checkpoint_every": 2,
                "learning_rate": 1e-2}
N = 4


@pytest.fixture(scope="module")
def vanilla_checkpoint(arrays, tmp_path_factory):
    out = tmp_path_factory.mktemp("tre") / "vanilla"
    run_loop(Trainer.create(TrainConfig.from_dict(TINY_VANILLA), arrays), out, "synthetic", progress=False)
    return out


@pytest.fixture(scope="module")
def windows(arrays, cfg):
    w = batches.sample_windows(arrays, jax.random.PRNGKey(1), N, cfg.horizon)
    return {k: np.asarray(v) for k, v in w.items()}


def test_tre_is_zero_for_identical_trajectories():
    X = np.random.default_rng(0).normal(size=(5, 16, S.STATE_DIM))
    assert np.array_equal(tre(X, X.copy()), np.zeros(5))
    assert all(np.array_equal(v, np.zeros(5)) for v in tre_by_group(X, X.copy()).values())


def test_speed_bias_compares_mean_base_frame_forward_speeds(home):
    ref = np.tile(home, (3, 16, 1))
    ref[..., S.BASE_QUAT] = [1.0, 0.0, 0.0, 0.0]  # level and facing +x: base frame = world frame
    ref[..., S.BASE_LINVEL] = [1.2, 0.0, 0.0]
    ref[2, :, S.BASE_LINVEL] = [-1.0, 0.0, 0.0]  # walking backwards
    gen = ref.copy()
    gen[0, :, S.BASE_LINVEL] = [0.6, 0.3, 0.0]  # slower forward, some sideways
    gen[1, :, S.BASE_QUAT] = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # yawed 90 deg: world +x is body -y
    gen[2, :, S.BASE_LINVEL] = [-0.5, 0.0, 0.0]  # slower backwards is slower too
    np.testing.assert_allclose(speed_bias(ref, gen), [-0.6, -1.2, -0.5], atol=1e-12)
    assert np.array_equal(speed_bias(ref, ref.copy()), np.zeros(3))


def test_tre_is_the_mean_squared_difference_over_steps_and_dimensions():
    ref = np.random.default_rng(1).normal(size=(3, 16, S.STATE_DIM))
    gen = ref.copy()
    gen[0, :, S.GROUPS["base_velocity"]] += 0.5  # 6 of the 37 dimensions, every step
    gen[2, :8] -= 2.0  # every dimension, half of the steps
    expected = np.array([0.25 * 6 / 37, 0.0, 4.0 / 2])
    np.testing.assert_allclose(tre(ref, gen), expected, rtol=1e-12)
    groups = tre_by_group(ref, gen)
    np.testing.assert_allclose(groups["base_velocity"], [0.25, 0.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(groups["joint_position"], [0.0, 0.0, 2.0], rtol=1e-12)


def test_tre_rejects_mismatched_shapes():
    with pytest.raises(UserInputError, match=r"TRE: expected reference and generated of the same shape"):
        tre(np.zeros((2, 16, 37)), np.zeros((2, 15, 37)))
    with pytest.raises(UserInputError, match="TRE"):
        tre(np.zeros((2, 16, 36)), np.zeros((2, 16, 36)))


def test_every_method_draws_the_same_state_noise_for_a_seed(cfg):
    noise = {m: np.asarray(initial_noise(FlowModel(TrainConfig(method=m), cfg, None, None), jax.random.PRNGKey(5), N))
             for m in METHODS}
    for m in METHODS:
        np.testing.assert_array_equal(noise[m][..., : S.STATE_DIM], noise["dynaflow"])
    assert noise["sa"].shape[-1] == S.STATE_DIM + S.ACTION_DIM


def test_tre_is_reproducible_for_a_noise_seed_and_changes_with_it(vanilla_checkpoint, windows):
    def tre_for(seed):
        planner = load_planner(vanilla_checkpoint, fixed_noise_seed=seed, batch=N)
        states, actions = planner.plan_batch(windows["x0"], windows["cond"])
        assert actions is None
        return tre(windows["X1"], states)

    first, again, other = tre_for(7), tre_for(7), tre_for(8)
    assert np.all(np.isfinite(first)) and np.all(first > 0)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other, rtol=1e-4, atol=0)
