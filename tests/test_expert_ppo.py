"""A tiny brax PPO run: it writes the policy file and curve, is deterministic per seed, and the policy
reloads and acts without brax, matching brax's own deterministic action."""

import dataclasses
import json
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from dynaflow_drake.cli import main  # noqa: E402
from dynaflow_drake.errors import UserInputError  # noqa: E402
from dynaflow_drake.expert.env import EnvConfig, RewardWeights  # noqa: E402
from dynaflow_drake.expert.policy import ACTIVATIONS, load_expert, mlp_action, read_policy  # noqa: E402
from dynaflow_drake.expert.ppo import CURVE_JSON, CURVE_PNG, INIT_COUNT, network_factory, preset, template, train  # noqa: E402
from dynaflow_drake.expert.train_state import TRAIN_STATE, load_state, params_from_policy, save_state  # noqa: E402
from dynaflow_drake.robot.config import REPO_ROOT  # noqa: E402

SEED = 3
SHIPPED = REPO_ROOT / "models" / "expert" / "expert_policy.npz"


@pytest.fixture(scope="module")
def trained(tmp_path_factory, cfg):
    out = tmp_path_factory.mktemp("expert_a")
    lines = []
    summary = train(out, cfg, preset("cpu-tiny"), seed=SEED, log=lines.append)
    return out, summary, lines


@pytest.mark.slow
def test_training_writes_policy_and_curve(trained):
    out, summary, lines = trained
    tiny = preset("cpu-tiny")
    assert summary["env_steps"] >= tiny.num_timesteps and summary["complete"]
    curve = json.loads((out / CURVE_JSON).read_text())["curve"]
    assert len(curve) == tiny.num_evals
    assert [c["steps"] for c in curve] == sorted({c["steps"] for c in curve})
    assert all(np.isfinite(c["eval_reward"]) for c in curve)
    assert (out / CURVE_PNG).read_bytes()[:4] == b"\x89PNG"
    assert any("steps/s" in line for line in lines)
    w = read_policy(out / "expert_policy.npz")
    assert w.meta["training"]["env_steps"] == summary["env_steps"] and w.meta["seed"] == SEED
    assert [k.shape for k in w.kernels] == [(58, 32), (32, 32), (32, 24)]
    assert np.all(w.obs_std > 0) and np.any(w.obs_mean != 0), "the normalizer should have seen data"


@pytest.mark.slow
def test_training_is_deterministic_for_a_seed(trained, tmp_path, cfg):
    out, _, _ = trained
    train(tmp_path, cfg, preset("cpu-tiny"), seed=SEED, log=lambda s: None)
    a, b = read_policy(out / "expert_policy.npz"), read_policy(tmp_path / "expert_policy.npz")
    for x, y in zip(a.kernels + a.biases + (a.obs_mean, a.obs_std), b.kernels + b.biases + (b.obs_mean, b.obs_std)):
        np.testing.assert_array_equal(x, y)


LOAD_WITHOUT_BRAX = """
import json, sys
sys.modules["brax"] = None  # any import of brax now fails
import jax, jax.numpy as jnp
from dynaflow_drake.expert.policy import load_expert
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.robot.config import GO1
e = load_expert(sys.argv[1], GO1)
x = jnp.asarray(keyframe_state(GO1), jnp.float32)[None].repeat(3, 0)
cmd = jnp.asarray([[1.0, 0.0, 0.0], [0.5, 0.2, -0.3], [2.0, 0.0, 0.5]])
gait = jnp.asarray([0, 1, 0], jnp.int32)
carry = e.init_carry(jax.random.PRNGKey(0), 3)

def body(c, _):
    c, u = e.act(c, x, cmd, gait)
    return c, u

c1, U = jax.jit(lambda c: jax.lax.scan(body, c, None, length=4))(carry)
print(json.dumps({"name": e.name, "gaits": list(e.gaits), "U": jax.device_get(U).tolist(),
                  "phase0": carry["phase"].tolist(), "phase4": c1["phase"].tolist(),
                  "last": jax.device_get(c1["last_action"]).tolist(), "brax": "brax" in sys.modules and sys.modules["brax"] is not None}))
"""


@pytest.mark.slow
def test_policy_loads_and_acts_without_brax(trained, cfg):
    out, _, _ = trained
    res = subprocess.run([sys.executable, "-c", LOAD_WITHOUT_BRAX, str(out)], capture_output=True, text=True,
                         cwd=REPO_ROOT, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    r = json.loads(res.stdout.strip().splitlines()[-1])
    U = np.asarray(r["U"])
    assert U.shape == (4, 3, 12) and np.all(np.abs(U) <= 1.0) and not r["brax"]
    assert r["gaits"] == ["trot", "bound"]
    np.testing.assert_allclose(r["last"], U[-1], atol=1e-7)
    spec = load_expert(out, cfg).spec
    freq = np.asarray(spec.frequency_hz)[[0, 1, 0]]
    np.testing.assert_allclose(np.mod(np.asarray(r["phase0"]) + 4 * freq * cfg.control_dt, 1.0), r["phase4"], atol=1e-5)


@pytest.mark.slow
def test_policy_matches_brax_deterministic_action(trained):
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import networks as ppo_networks

    out, _, _ = trained
    w = read_policy(out / "expert_policy.npz")
    tiny = preset("cpu-tiny")
    obs_dim = w.obs_mean.shape[0]
    nets = ppo_networks.make_ppo_networks({"state": (obs_dim,), "privileged_state": (obs_dim + 8,)}, 12,
                                          preprocess_observations_fn=running_statistics.normalize,
                                          policy_hidden_layer_sizes=tiny.policy_hidden, value_hidden_layer_sizes=tiny.value_hidden,
                                          activation=ACTIVATIONS[tiny.activation], policy_obs_key="state", value_obs_key="privileged_state")
    brax_params = {"params": {f"hidden_{i}": {"kernel": jnp.asarray(k), "bias": jnp.asarray(b)}
                              for i, (k, b) in enumerate(zip(w.kernels, w.biases))}}
    shapes = {"state": specs.Array((obs_dim,), jnp.dtype("float32")), "privileged_state": specs.Array((obs_dim + 8,), jnp.dtype("float32"))}
    normalizer = running_statistics.init_state(shapes)
    normalizer = normalizer.replace(mean={**normalizer.mean, "state": jnp.asarray(w.obs_mean)},
                                    std={**normalizer.std, "state": jnp.asarray(w.obs_std)})
    policy = ppo_networks.make_inference_fn(nets)((normalizer, brax_params, None), deterministic=True)
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, obs_dim)) * w.obs_std + w.obs_mean
    want, _ = policy({"state": obs, "privileged_state": jnp.zeros((5, obs_dim + 8))}, jax.random.PRNGKey(0))
    params = {"kernels": w.kernels, "biases": w.biases, "obs_mean": w.obs_mean, "obs_std": w.obs_std}
    got = mlp_action(params, obs, ACTIVATIONS[tiny.activation])
    np.testing.assert_allclose(got, want, atol=1e-5)


@pytest.mark.slow
def test_load_rejects_other_conventions_and_bad_files(trained, tmp_path, cfg):
    out, _, _ = trained
    with pytest.raises(UserInputError, match="conventions"):
        load_expert(out, dataclasses.replace(cfg, kp=cfg.kp + 1.0))
    with pytest.raises(UserInputError, match="not found"):
        load_expert(tmp_path / "missing.npz", cfg)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(UserInputError, match="bad.npz"):
        load_expert(bad, cfg)


def test_cli_rejects_bad_train_arguments(tmp_path, capsys):
    assert main(["expert", "train", "--out", str(tmp_path), "--config", "huge"]) == 2
    assert "--config" in capsys.readouterr().err
    assert main(["expert", "train", "--out", str(tmp_path), "--config", "cpu-tiny", "--timesteps", "0"]) == 2
    assert main(["expert", "train", "--out", str(tmp_path), "--config", "cpu-tiny", "--resume"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["expert", "train", "--out", str(tmp_path), "--config", "cpu", "--resume", "--init-from", str(SHIPPED)]) == 2
    assert "--init-from" in capsys.readouterr().err
    for bad in ("nope=1", "contact_match=high"):
        assert main(["expert", "train", "--out", str(tmp_path), "--config", "cpu-tiny", "--reward-weight", bad]) == 2
        assert f"--reward-weight {bad}: expected" in capsys.readouterr().err


def test_a_fine_tune_starts_from_the_policy_file_and_its_state_round_trips(cfg, tmp_path):
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    from dynaflow_drake.expert.env import Go1GaitEnv

    env, cpu = Go1GaitEnv(cfg), preset("cpu")
    factory = network_factory(cpu)
    w = read_policy(SHIPPED)
    params = params_from_policy(template(env, factory, 0), w, INIT_COUNT, "shipped")
    assert int(params[0].count.lo) == INIT_COUNT and float(params[0].std["privileged_state"][-1]) == 1.0
    nets = factory(env.observation_size, env.action_size, preprocess_observations_fn=running_statistics.normalize)
    policy = ppo_networks.make_inference_fn(nets)(params, deterministic=True)
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, w.obs_mean.shape[0])) * w.obs_std + w.obs_mean
    want, _ = policy({"state": obs, "privileged_state": jnp.zeros((5,) + env.observation_size["privileged_state"])}, jax.random.PRNGKey(0))
    got = mlp_action({"kernels": w.kernels, "biases": w.biases, "obs_mean": w.obs_mean, "obs_std": w.obs_std}, obs, ACTIVATIONS["swish"])
    np.testing.assert_allclose(got, want, atol=1e-6)

    save_state(tmp_path / TRAIN_STATE, params, {"env_steps": 7})
    back, progress = load_state(tmp_path / TRAIN_STATE, template(env, factory, 1))
    assert progress == {"env_steps": 7}
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(back)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(UserInputError, match="shipped: 4 policy layers, the network has 3"):
        params_from_policy(template(env, network_factory(preset("cpu-tiny")), 0), w, INIT_COUNT, "shipped")
    narrow = network_factory(dataclasses.replace(cpu, policy_hidden=(256, 256, 128)))
    with pytest.raises(UserInputError, match=r"has shape \(512,\), the network needs \(256,\)"):
        params_from_policy(template(env, narrow, 0), w, INIT_COUNT, "shipped")


@pytest.mark.slow
def test_a_run_resumes_where_it_stopped(trained, tmp_path, cfg):
    out, summary, _ = trained
    run = tmp_path / "run"
    shutil.copytree(out, run)
    tiny = preset("cpu-tiny")
    with pytest.raises(UserInputError, match="holds a training run; pass --resume"):
        train(run, cfg, tiny, seed=SEED, log=lambda s: None)
    with pytest.raises(UserInputError, match="other settings \\(seed\\)"):
        train(run, cfg, tiny, seed=SEED + 1, resume=True, log=lambda s: None)
    with pytest.raises(UserInputError, match="is complete"):
        train(run, cfg, tiny, seed=SEED, resume=True, log=lambda s: None)
    more = dataclasses.replace(tiny, num_timesteps=3 * summary["env_steps"])
    resumed = train(run, cfg, more, seed=SEED, resume=True, log=lambda s: None)
    assert resumed["env_steps"] > summary["env_steps"] and resumed["segments"] == 2 and resumed["wall_s"] > summary["wall_s"]
    curve = json.loads((run / CURVE_JSON).read_text())["curve"]
    assert [c["steps"] for c in curve][: tiny.num_evals] == [c["steps"] for c in json.loads((out / CURVE_JSON).read_text())["curve"]]
    assert curve[-1]["steps"] == resumed["env_steps"] and len(curve) > tiny.num_evals
    before, after = read_policy(out / "expert_policy.npz"), read_policy(run / "expert_policy.npz")
    assert after.meta["training"]["env_steps"] == resumed["env_steps"] and not np.array_equal(before.kernels[0], after.kernels[0])
    with pytest.raises(UserInputError, match="not found"):
        train(tmp_path / "empty", cfg, tiny, seed=SEED, resume=True, log=lambda s: None)
    # A new run from the resumed run's state (policy, value net, statistics), with another reward weight.
    env_cfg = EnvConfig(weights=RewardWeights(contact_match=1.0))
    train(tmp_path / "next", cfg, tiny, seed=SEED, env_cfg=env_cfg, init_from=run, log=lambda s: None)
    meta = read_policy(tmp_path / "next" / "expert_policy.npz").meta
    assert meta["init_from"]["env_steps"] == resumed["env_steps"] and meta["init_from"]["path"].endswith(TRAIN_STATE)
    assert meta["env_config"]["weights"]["contact_match"] == 1.0
