"""DynaFlow core: network size, feasibility by construction, checkpoints, resume, NaN stop, data parallel."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.checkpoint import MANIFEST, WEIGHTS, load_checkpoint
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.dit import DiTConfig, count_params
from dynaflow_drake.flow.methods import Method
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.flow.train import NonFiniteError, Trainer, carry_metrics, run_loop, train
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S

TINY = {"method": "dynaflow", "model": "small", "batch_size": 8, "steps": 4, "log_every": 2, "checkpoint_every": 2}
# float32 Φ compiled in two programs vs MuJoCo C float64: rounding amplified over 16 contact steps.
PHI_TOLERANCE = {"base_position": 1e-4, "orientation": 1e-4, "joint_position": 2e-4, "base_velocity": 5e-3, "joint_velocity": 5e-3}


@pytest.fixture(scope="module")
def trained(arrays, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "run"
    trainer = Trainer.create(TrainConfig.from_dict(TINY), arrays)
    run_loop(trainer, out, "synthetic", progress=False)
    return trainer, out


def test_default_network_is_about_10_3M_parameters():
    net = Method("dynaflow").network(DiTConfig.preset("default"))
    shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, 16, 37)), jnp.zeros((1, 39)), jnp.zeros((1,)))
    n = count_params(shapes)
    assert abs(n - 10.3e6) < 0.2e6, n


def test_training_writes_checkpoint_metrics_and_plot(trained):
    trainer, out = trained
    meta = json.loads((out / MANIFEST).read_text())
    assert meta["step"] == 4 and trainer.step == 4
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [2, 4] and all(np.isfinite(r["loss"]) for r in rows)
    assert (out / "loss.png").stat().st_size > 1000


def test_sampled_states_equal_phi_of_sampled_actions(cfg, home, trained):
    """The MJX sampler's states are Φ(x0, its actions); the CPU planner (MuJoCo C final rollout) agrees."""
    mjx_planner = load_planner(trained[1], fixed_noise_seed=0, c_rollout=False)
    states, actions = mjx_planner.plan(home, np.zeros(39))
    assert states.shape == (16, 37) and actions.shape == (16, 12)
    assert np.abs(actions).max() <= 1.0
    ref = MujocoRollout(cfg).rollout(home, actions)
    for group, sl in S.GROUPS.items():
        assert np.abs(states[:, sl] - ref[:, sl]).max() < PHI_TOLERANCE[group], group
    c_states, c_actions = load_planner(trained[1], fixed_noise_seed=0, c_rollout=True).plan(home, np.zeros(39))
    np.testing.assert_allclose(c_actions, actions, atol=1e-5)  # the same network in two compiled programs
    np.testing.assert_array_equal(c_states, MujocoRollout(cfg).rollout(home, c_actions))


def test_checkpoint_round_trip_gives_the_same_plans(home, trained):
    a = load_planner(trained[1], fixed_noise_seed=3)
    b = load_planner(trained[1], fixed_noise_seed=3)
    c = np.random.default_rng(0).normal(size=39)
    sa, ua = a.plan(home, c)
    sb, ub = b.plan(home, c)
    assert np.array_equal(sa, sb) and np.array_equal(ua, ub)
    assert np.array_equal(sa, a.plan(home, c)[0])  # fixed noise: reproducible
    ckpt = load_checkpoint(trained[1])
    for x, y in zip(jax.tree_util.tree_leaves(ckpt.ema_params), jax.tree_util.tree_leaves(trained[0].state["ema_params"])):
        assert np.array_equal(np.asarray(x), np.asarray(y))


def test_resume_continues_step_count_and_loss(arrays, trained, tmp_path):
    full_trainer, full_out = trained
    config = TrainConfig.from_dict({**TINY, "steps": 2})
    first = Trainer.create(config, arrays)
    run_loop(first, tmp_path, "synthetic", progress=False)
    ckpt = load_checkpoint(tmp_path, with_train_state=True)
    assert ckpt.meta["step"] == 2
    resumed = Trainer.create(dataclasses.replace(config, steps=4), arrays, normalizers=(first.model.state_norm, first.model.cond_norm))
    resumed.restore(ckpt.train_state)
    assert resumed.step == 2
    run_loop(resumed, tmp_path, "synthetic", progress=False)
    assert resumed.step == 4
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    ref = [json.loads(line) for line in (full_out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [2, 4]
    np.testing.assert_allclose([r["loss"] for r in rows], [r["loss"] for r in ref], rtol=1e-5)
    for x, y in zip(jax.tree_util.tree_leaves(resumed.state["params"]), jax.tree_util.tree_leaves(full_trainer.state["params"])):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-7)


def test_init_from_starts_at_the_checkpoints_ema_weights_and_step(arrays, trained, tmp_path):
    source = load_checkpoint(trained[1])
    config = TrainConfig.from_dict({**TINY, "steps": 6})
    warm = Trainer.create(config, arrays, normalizers=(trained[0].model.state_norm, trained[0].model.cond_norm))
    warm.warm_start(source)
    assert warm.step == 4 and int(warm.state["opt_state"][1][0].count) == 0  # a fresh Adam state
    for x, y in zip(jax.tree_util.tree_leaves(warm.state["params"]), jax.tree_util.tree_leaves(source.ema_params)):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    carry_metrics(trained[1], tmp_path, warm.step)  # as train() does: the source's curve continues
    run_loop(warm, tmp_path, "synthetic", progress=False)
    meta = load_checkpoint(tmp_path).meta
    assert meta["step"] == 6 and meta["init_from"]["step"] == 4 and meta["init_from"]["path"] == str(trained[1])
    assert [json.loads(line)["step"] for line in (tmp_path / "metrics.jsonl").read_text().splitlines()] == [2, 4, 6]

    wider = Trainer.create(TrainConfig.from_dict({**TINY, "model": {**config.to_dict()["model"], "d_model": 64}}), arrays)
    with pytest.raises(UserInputError, match="--init-from a checkpoint with another model"):
        wider.warm_start(source)
    with pytest.raises(UserInputError, match="pass one of them"):
        train(tmp_path / "no_dataset.npz", config, tmp_path / "new", resume=True, init_from=trained[1])


def test_corrupted_or_mismatched_checkpoints_are_refused(trained, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(trained[1], bad)
    shard = next(bad.glob(f"{WEIGHTS}.*.000"))
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(UserInputError, match="sha256 does not match"):
        load_planner(bad)

    other = tmp_path / "other_model"
    shutil.copytree(trained[1], other)
    meta = json.loads((other / MANIFEST).read_text())
    meta["model_hash"] = "0" * 64
    (other / MANIFEST).write_text(json.dumps(meta))
    with pytest.raises(UserInputError, match="model hash mismatch"):
        load_planner(other)

    resized = tmp_path / "resized"
    shutil.copytree(trained[1], resized)
    meta = json.loads((resized / MANIFEST).read_text())
    meta["train_config"]["model"]["d_model"] = 64
    (resized / MANIFEST).write_text(json.dumps(meta))
    with pytest.raises(UserInputError, match="do not match the model config|has shape"):
        load_planner(resized)

    with pytest.raises(UserInputError, match="not a checkpoint"):
        load_planner(tmp_path / "missing")


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(arrays, trained, tmp_path):
    shutil.copytree(trained[1], tmp_path / "run")
    before = (tmp_path / "run" / MANIFEST).read_text()
    poisoned = {**arrays, "states": arrays["states"].at[:, :, 19].set(jnp.nan)}
    trainer = Trainer.create(TrainConfig.from_dict({**TINY, "steps": 8}), poisoned, normalizers=(trained[0].model.state_norm, trained[0].model.cond_norm))
    trainer.restore(load_checkpoint(tmp_path / "run", with_train_state=True).train_state)
    with pytest.raises(NonFiniteError, match="non-finite"):
        run_loop(trainer, tmp_path / "run", "synthetic", progress=False)
    assert (tmp_path / "run" / MANIFEST).read_text() == before
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree_util.tree_leaves(trainer.state["params"]))


@pytest.mark.slow
def test_two_devices_give_the_same_loss_as_one():
    script = Path(__file__).with_name("two_device_loss.py")
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=1500)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["devices"] == 2
    np.testing.assert_allclose(result["two"], result["one"], rtol=1e-5)
