"""The authors' recipe ingredients as training-config keys: initial-state perturbation, gait-id dropout,
proprioceptive conditioning, per-step and per-dimension weights; each off by default."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.data.conditioning import COND_SLICES, conditioning, network_columns
from dynaflow_drake.data.dataset import Dataset, save_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.augment import PERTURBABLE, augment, perturbation_scale
from dynaflow_drake.flow.checkpoint import save_checkpoint
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.model import network_input
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.flow.train import fit_normalizers, loss_fn, train, Trainer, window_mask
from dynaflow_drake.robot import state as S

NOISE = {"joint_position": 0.05, "base_linear_velocity": 0.1, "base_angular_velocity": 0.25}  # the authors' magnitudes


def _batch(arrays, n=512):
    return batches.sample_windows(arrays, jax.random.PRNGKey(0), n, 16)


def test_perturbation_moves_only_the_chosen_parts_within_their_bounds_and_recomputes_c(arrays):
    batch = _batch(arrays)
    out = augment(batch, jax.random.PRNGKey(1), perturbation_scale(NOISE), 0.0)
    dx = np.asarray(out["x0"] - batch["x0"])
    for name, part in PERTURBABLE.items():
        assert np.abs(dx[:, part]).max() <= NOISE[name] + 1e-6
        assert np.abs(dx[:, part]).max() > 0.8 * NOISE[name]  # the noise spans its range
    untouched = np.ones(S.STATE_DIM, bool)
    for part in PERTURBABLE.values():
        untouched[part] = False
    assert not dx[:, untouched].any()
    np.testing.assert_array_equal(out["X1"], batch["X1"])  # the target stays the demonstration
    gait = np.argmax(np.asarray(batch["cond"][:, COND_SLICES["gait"]]), axis=1)
    want = conditioning(np.asarray(out["x0"]), gait, np.asarray(batch["cond"][:, COND_SLICES["command"]]))
    np.testing.assert_allclose(out["cond"], want, atol=1e-5)


def test_gait_dropout_zeroes_that_fraction_of_gait_inputs_and_nothing_else(arrays):
    batch = _batch(arrays, 4096)
    out = augment(batch, jax.random.PRNGKey(2), perturbation_scale({}), 0.1)
    gait = np.asarray(out["cond"][:, COND_SLICES["gait"]])
    dropped = gait.sum(axis=1) == 0
    assert 0.08 < dropped.mean() < 0.12
    rest = np.delete(np.arange(39), np.arange(39)[COND_SLICES["gait"]])
    np.testing.assert_array_equal(np.asarray(out["cond"])[:, rest], np.asarray(batch["cond"])[:, rest])
    np.testing.assert_array_equal(out["x0"], batch["x0"])


def test_everything_off_returns_the_batch_unchanged(arrays):
    batch = _batch(arrays, 64)
    out = augment(batch, jax.random.PRNGKey(3), perturbation_scale({}), 0.0)
    for k in batch:
        np.testing.assert_array_equal(out[k], batch[k])


def test_proprioceptive_network_reads_no_base_linear_velocity(arrays):
    cols = network_columns("proprioceptive")
    assert len(cols) == 36 and not set(range(39)[COND_SLICES["linvel"]]) & set(cols)
    config = TrainConfig.from_dict({"model": "small", "conditioning": "proprioceptive"})
    _, cond_norm = fit_normalizers(arrays, config)
    assert cond_norm.mean.shape == (36,)
    c = np.random.default_rng(0).normal(size=(4, 39))
    np.testing.assert_array_equal(network_input(c, config, np), c[:, cols])


def test_proprioceptive_planner_actions_ignore_base_height_and_linear_velocity(arrays, home, tmp_path):
    """With one flow step the plan's actions depend on c alone, and c's network part holds neither: a hardware
    estimate of base height and linear velocity cannot change what the robot is commanded."""
    config = TrainConfig.from_dict({"model": "small", "conditioning": "proprioceptive", "batch_size": 8})
    trainer = Trainer.create(config, arrays)
    leaves, tree = jax.tree_util.tree_flatten(trainer.state["ema_params"])  # a fresh DiT's output layer is zero
    keys = jax.random.split(jax.random.PRNGKey(0), len(leaves))
    params = tree.unflatten([p + 0.2 * jax.random.normal(k, p.shape) for p, k in zip(leaves, keys)])
    save_checkpoint(tmp_path / "ck", trainer.manifest("synthetic"), params)
    planner = load_planner(tmp_path / "ck")
    moved = home.copy()
    moved[2] += 0.05
    moved[S.BASE_LINVEL] = [0.7, -0.2, 0.1]
    command = np.array([1.0, 0.0, 0.0])
    _, a = planner.plan(home, conditioning(home, 0, command), key=5)
    _, b = planner.plan(moved, conditioning(moved, 0, command), key=5)
    np.testing.assert_array_equal(a, b)
    moved[S.JOINT_VEL] += 0.5  # a proprioceptive part does change the plan
    _, c = planner.plan(moved, conditioning(moved, 0, command), key=5)
    assert np.abs(c - a).max() > 1e-4


def test_authors_per_dimension_and_per_step_weights():
    config = TrainConfig.from_dict({
        "state_weights": {"base_position": 1, "orientation": 50, "joint_position": 10, "base_linvel": 50,
                          "base_angvel": 5, "yaw_rate": 20, "joint_velocity": 0.1},
        "time_weights": [5.0] + [1.0] * 14 + [2.5]})
    w = config.weights()
    assert w[0, S.BASE_QUAT].tolist() == [250.0] * 4 and w[15, S.JOINT_POS].tolist() == [25.0] * 12
    np.testing.assert_allclose(w[1, S.BASE_ANGVEL], [5, 5, 20])
    np.testing.assert_allclose(w[1, S.JOINT_VEL], 0.1)


def test_gait_state_weights_override_the_bound_windows_only():
    config = TrainConfig.from_dict({"state_weights": {"base_xy": 8.0, "roll_pitch": 0.5},
                                    "gait_state_weights": {"bound": {"orientation": 50.0, "joint_velocity": 0.1}}})
    trot, bound, gallop = config.gait_weights()
    np.testing.assert_array_equal(trot, config.weights())
    np.testing.assert_array_equal(gallop, config.weights())
    np.testing.assert_allclose(bound[0, S.JOINT_VEL], 0.1)
    # key by key: the bound's orientation override leaves the finer roll_pitch of state_weights in place
    assert bound[0, S.BASE_QUAT].tolist().count(50.0) == 2 and bound[0, S.BASE_QUAT].tolist().count(0.5) == 2
    assert bound[0, S.BASE_POS].tolist()[:2] == [8.0, 8.0]


def test_each_window_takes_its_gaits_mask(arrays):
    config = TrainConfig.from_dict({"gait_state_weights": {"bound": {"joint_velocity": 0.0}}})
    weights = jnp.asarray(config.gait_weights())
    gait = np.arange(64) % 2  # trot and bound windows
    cond = np.asarray(_batch(arrays, 64)["cond"]).copy()
    cond[:, COND_SLICES["gait"]] = np.eye(3)[gait]
    batch = {"cond": jnp.asarray(cond)}
    mask = np.asarray(window_mask(weights, batch["cond"]))
    assert mask.shape == (64, 16, 37)
    np.testing.assert_array_equal(mask[gait == 1][:, :, S.JOINT_VEL], 0.0)
    np.testing.assert_array_equal(mask[gait == 0], config.weights()[None].repeat((gait == 0).sum(), 0))
    np.testing.assert_array_equal(window_mask(jnp.asarray(config.weights()), batch["cond"]), config.weights())


def test_a_per_window_mask_weights_each_windows_loss(arrays):
    """loss_fn with a (B, H, D) mask: zero where every window's mask is zero, and linear in one window's mask."""
    model = Trainer.create(TrainConfig.from_dict({"model": "small", "batch_size": 8}), arrays).model

    class Identity:  # predicts z_t itself: the loss is then a fixed function of the mask
        def __getattr__(self, name):
            return getattr(model, name)

        def predict_x1(self, params, z_t, cond, t, x0):
            return z_t, None, None

    batch = {k: v[:4] for k, v in _batch(arrays, 4).items()}
    mask = np.ones((4, 16, 37), np.float32)
    key = jax.random.PRNGKey(2)
    full = float(loss_fn(Identity(), jnp.asarray(mask), None, batch, key))
    mask[1:] = 0.0
    first = float(loss_fn(Identity(), jnp.asarray(mask), None, batch, key))
    assert float(loss_fn(Identity(), jnp.zeros((4, 16, 37)), None, batch, key)) == 0.0
    assert 0.0 < first < full
    mask[0] *= 3.0
    assert float(loss_fn(Identity(), jnp.asarray(mask), None, batch, key)) == pytest.approx(3 * first, rel=1e-5)


@pytest.mark.parametrize("change,match", [
    ({"initial_state_noise": {"base_height": 0.1}}, "unknown parts"),
    ({"initial_state_noise": {"joint_position": -0.1}}, "finite half-widths"),
    ({"initial_state_noise": {"joint_position": float("nan")}}, "initial_state_noise.joint_position: expected a finite number"),
    ({"gait_dropout": 1.0}, "gait_dropout"),
    ({"conditioning": "vision"}, "conditioning"),
    ({"conditioning": "proprioceptive", "command_error_input": True}, "command_error_input"),
    ({"gait_state_weights": {"pace": {"orientation": 2.0}}}, "gait_state_weights: unknown gaits"),
    ({"gait_state_weights": {"bound": {"pitch": 2.0}}}, "gait_state_weights.bound: unknown groups"),
    ({"gait_state_weights": {"bound": {"orientation": -1.0}}}, "gait_state_weights.bound.orientation"),
])
def test_bad_recipe_values_are_one_line_errors(change, match):
    with pytest.raises(UserInputError, match=match):
        TrainConfig.from_dict(change)


def test_old_manifests_mean_what_they_meant():
    """A config recorded before these keys existed loads with every ingredient off."""
    old = {k: v for k, v in TrainConfig.load("command-small").to_dict().items()
           if k not in ("initial_state_noise", "gait_dropout", "conditioning", "gait_state_weights")}
    config = TrainConfig.from_dict(old)
    assert (config.initial_state_noise, config.gait_dropout, config.conditioning, config.gait_state_weights) == ({}, 0.0, "full", {})
    assert config == TrainConfig.load("command-small")


def test_train_refuses_constant_command_windows_where_every_window_crosses_a_change(tmp_path, random_action_dataset):
    _, ds = random_action_dataset
    commands = np.zeros_like(ds.commands)
    commands[:, ::2, 0] = 0.5  # a new command every tick
    path = tmp_path / "changing.npz"
    save_dataset(path, Dataset(ds.states, commands, ds.gait, ds.actions, ds.meta))
    config = dataclasses.replace(TrainConfig.load("small"), constant_command_windows=True)
    with pytest.raises(UserInputError, match=r"constant_command_windows: no window of 16 steps keeps its command and gait"):
        train(path, config, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
