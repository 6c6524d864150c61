"""Training windows (flow/batches, what `dynaflow train` samples): shapes and values of x0/X1/U/cond, and the split."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.data.command_gap import constant_command_windows
from dynaflow_drake.data.conditioning import COND_DIM, COND_SLICES, GAITS, conditioning
from dynaflow_drake.data.dataset import Dataset, make_meta
from dynaflow_drake.data.split import split_by_trajectory
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow import batches
from dynaflow_drake.robot import state as S

N, T, H = 6, 30, 16
CHANGE = 8  # step of the command change; windows start at 0 .. T - H - 1 = 13


@pytest.fixture(scope="module")
def ds(cfg, home):
    """Trajectories walking forward (x grows), with distinct noise, commands and gaits; the last one falls."""
    rng = np.random.default_rng(0)
    states = np.tile(home, (N, T, 1)) + rng.normal(0, 0.05, (N, T, 37))
    states[:, :, 0] += 0.02 * np.arange(T) + 5.0 * np.arange(N)[:, None]
    states[:, :, 1] += 3.0
    states[:, :, 2] = home[2]
    states[:, :, S.BASE_QUAT] /= np.linalg.norm(states[:, :, S.BASE_QUAT], axis=-1, keepdims=True)
    states[-1, 20:, 2] = 0.05  # base on the floor: a fall
    commands = np.repeat(rng.uniform(-1, 1, (N, 1, 3)), T, axis=1)
    commands[:, CHANGE:, 0] += 0.5  # a command change mid-way
    gait = np.repeat((np.arange(N) % 2)[:, None], T, axis=1)
    meta = make_meta(cfg, seed=0, source="test", expert="none", precision="float32", created_at="2020-01-01T00:00:00+00:00")
    return Dataset(states.astype(np.float32), commands.astype(np.float32), gait.astype(np.int32),
                   rng.uniform(-1, 1, (N, T, 12)).astype(np.float32), meta)


def _windows(ds, idx):
    """Every window of trajectories idx through batches.windows_at, with their (trajectory, start) labels."""
    arrays = batches.device_arrays(ds, idx, H)
    n, t = np.meshgrid(np.arange(len(idx)), np.arange(T - H), indexing="ij")
    w = jax.tree_util.tree_map(np.asarray, batches.windows_at(arrays, jnp.asarray(n.ravel()), jnp.asarray(t.ravel()), H))
    return w, np.asarray(idx)[n.ravel()], t.ravel()


def test_windows_shapes_and_values(ds):
    idx = np.array([1, 3, 4])
    w, traj, start = _windows(ds, idx)
    M = len(idx) * (T - H)
    assert w["x0"].shape == (M, 37) and w["X1"].shape == (M, H, 37) and w["cond"].shape == (M, COND_DIM)
    assert w["U"].shape == (M, H, 12)
    for m in (0, 7, M - 1):
        i, t = traj[m], start[m]
        x0, X1 = ds.states[i, t], ds.states[i, t + 1:t + 1 + H]
        np.testing.assert_array_equal(w["x0"][m, 2:], x0[2:])
        np.testing.assert_array_equal(w["x0"][m, :2], 0.0)
        np.testing.assert_array_equal(w["X1"][m, :, 2:], X1[:, 2:])
        np.testing.assert_allclose(w["X1"][m, :, :2], X1[:, :2] - x0[:2], atol=1e-5)
        np.testing.assert_array_equal(w["U"][m], ds.actions[i, t:t + H])
        np.testing.assert_allclose(w["cond"][m], conditioning(x0, ds.gait[i, t], ds.commands[i, t]), atol=1e-5)
        np.testing.assert_array_equal(w["cond"][m, COND_SLICES["command"]], ds.commands[i, t])
        assert w["cond"][m, COND_SLICES["gait"]].tolist() == [float(g == ds.gait[i, t]) for g in range(len(GAITS))]


def test_window_command_follows_a_mid_way_change(ds):
    w, _, start = _windows(ds, [0])
    before, after = start < CHANGE, start >= CHANGE
    assert after.any() and before.any()
    np.testing.assert_array_equal(w["cond"][before, COND_SLICES["command"]], ds.commands[0, :CHANGE])
    np.testing.assert_array_equal(w["cond"][after, COND_SLICES["command"]], ds.commands[0, CHANGE:T - H])
    assert not np.array_equal(ds.commands[0, 0], ds.commands[0, CHANGE])


def test_state_only_windows_have_no_actions(ds):
    so = Dataset(ds.states, ds.commands, ds.gait, None, ds.meta)
    assert "U" not in _windows(so, [0])[0]


def test_horizon_must_fit(ds):
    with pytest.raises(UserInputError, match=r"trajectories have 30 steps, need more than the horizon 30"):
        batches.device_arrays(ds, [0], T)


def test_sampler_draws_windows_of_the_given_trajectories(ds):
    idx = np.array([0, 2, 5])
    arrays = batches.device_arrays(ds, idx, H)
    batch = batches.sample_windows(arrays, jax.random.PRNGKey(3), 64, H)
    again = batches.sample_windows(arrays, jax.random.PRNGKey(3), 64, H)
    assert batch["x0"].shape == (64, 37) and batch["X1"].shape == (64, H, 37) and batch["cond"].shape == (64, COND_DIM)
    np.testing.assert_array_equal(np.asarray(batch["X1"]), np.asarray(again["X1"]))
    ref, _, _ = _windows(ds, idx)
    for m in range(64):  # every sampled window is one of the enumerated ones
        d = np.abs(ref["X1"] - np.asarray(batch["X1"][m])).max(axis=(1, 2))
        assert d.min() < 1e-5


def test_split_is_disjoint_deterministic_and_leaves_out_falls(ds):
    train, held = split_by_trajectory(ds, 0.2, seed=0)
    assert not set(train) & set(held)
    assert sorted([*train, *held]) == list(range(N - 1)), "the fallen last trajectory is excluded"
    assert len(held) == 1
    assert [a.tolist() for a in split_by_trajectory(ds, 0.2, seed=0)] == [train.tolist(), held.tolist()]
    train_all, held_all = split_by_trajectory(ds, 0.5, seed=1, exclude_failed=False)
    assert len(train_all) + len(held_all) == N and len(held_all) == 3
    with pytest.raises(UserInputError, match=r"held_out_fraction: expected a value in \[0, 1\), got 1.5"):
        split_by_trajectory(ds, 1.5)


def test_constant_command_windows_leave_out_those_that_cross_a_change(ds):
    same = constant_command_windows(ds.commands, ds.gait, H)
    assert same.shape == (N, T - H)
    np.testing.assert_array_equal(same, np.broadcast_to(np.arange(T - H) >= CHANGE, same.shape))
    gait = ds.gait.copy()
    gait[0, CHANGE + 10:] = 1 - gait[0, 0]  # a gait switch at step 18 also breaks windows 8 … 13 of trajectory 0
    assert not constant_command_windows(ds.commands, gait, H)[0].any()


def test_the_sampler_draws_constant_command_windows_only(ds):
    idx = np.array([0, 2, 5])
    arrays = batches.device_arrays(ds, idx, H, constant_command=True)
    batch = batches.sample_windows(arrays, jax.random.PRNGKey(3), 64, H)
    ref, _, start = _windows(ds, idx)
    for m in range(64):
        d = np.abs(ref["X1"] - np.asarray(batch["X1"][m])).max(axis=(1, 2))
        assert start[d.argmin()] >= CHANGE and d.min() < 1e-5


def test_constant_command_windows_need_one(ds):
    every_tick = Dataset(ds.states, np.cumsum(np.ones_like(ds.commands), axis=1), ds.gait, ds.actions, ds.meta)
    with pytest.raises(UserInputError, match=r"constant_command_windows: no window of 16 steps keeps its command"):
        batches.device_arrays(every_tick, [0, 1], H, constant_command=True)
