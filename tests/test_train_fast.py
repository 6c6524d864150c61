"""The fast training recipes: presets build, a tiny run trains with finite loss and loads in the planner,
bfloat16 never reaches Φ, and the loss weights and flow-time skew do what the config says."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.data.conditioning import COND_SLICES, conditioning
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.checkpoint import MANIFEST
from dynaflow_drake.flow.config import FAST_PRESETS, TrainConfig
from dynaflow_drake.flow.model import FlowModel, command_error
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.flow.train import Trainer, loss_fn, run_loop
from dynaflow_drake.robot import state as S

# phi_unroll 1 on CPU: the unrolled scan only pays on a GPU and would add its own long compile here
TINY = {"model": "small", "batch_size": 8, "steps": 2, "log_every": 1, "checkpoint_every": 2, "warmup_steps": 1, "phi_unroll": 1}


@pytest.mark.parametrize("name", sorted(FAST_PRESETS))
def test_fast_presets_build(name):
    config = TrainConfig.load(name)
    if name != "command-small":
        assert config.batch_size * config.steps == 25_000 * 1024  # the paper's budget in windows
        assert config.network_dtype == "bfloat16"


@pytest.mark.slow
def test_fast_recipe_trains_and_its_checkpoint_plans(arrays, home, tmp_path):
    config = TrainConfig.from_dict({**FAST_PRESETS["command-fast"], **TINY})
    trainer = Trainer.create(config, arrays)
    run_loop(trainer, tmp_path / "run", "synthetic", progress=False)
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2] and all(np.isfinite(r["loss"]) for r in rows)
    assert rows[-1]["windows"] == 16 and rows[-1]["windows_per_s"] > 0
    meta = json.loads((tmp_path / "run" / MANIFEST).read_text())
    assert meta["throughput"]["compile_s"] > 0 and meta["throughput"]["steady_windows_per_s"] > 0
    assert meta["train_config"]["network_dtype"] == "bfloat16"
    states, actions = load_planner(tmp_path / "run", fixed_noise_seed=0).plan(home, np.zeros(39))
    assert np.isfinite(states).all() and actions.shape == (16, 12) and np.abs(actions).max() <= 1.0


def test_bfloat16_network_never_reaches_phi(arrays, monkeypatch):
    """The network computes in bfloat16, but Φ receives float32 actions and state (and computes at highest precision)."""
    config = TrainConfig.from_dict({**FAST_PRESETS["default-fast"], **TINY})
    trainer = Trainer.create(config, arrays)
    seen = []
    inner = FlowModel.rollout

    def spy(self):
        phi = inner(self)

        def rollout(x0, U):
            seen.append((x0.dtype, U.dtype))
            return phi(x0, U)
        return rollout

    monkeypatch.setattr(FlowModel, "rollout", spy)
    batch = jax.tree_util.tree_map(lambda a: a[:4], {"x0": arrays["states"][:4, 0], "X1": arrays["states"][:4, 1:17],
                                                      "cond": jnp.zeros((4, 39))})
    jax.make_jaxpr(lambda p: loss_fn(trainer.model, jnp.ones((16, 37)), p, batch, jax.random.PRNGKey(0)))(trainer.state["params"])
    assert seen == [(jnp.float32, jnp.float32)]
    dtypes = {str(p.dtype) for p in jax.tree_util.tree_leaves(trainer.state["params"])}
    assert dtypes == {"float32"}  # parameters stay float32; only the matmuls run in bfloat16


def test_subgroup_weights_override_their_group():
    config = TrainConfig.from_dict({"state_weights": {"base_position": 2.0, "base_xy": 8.0, "base_linvel_z": 0.5}})
    w = config.weights()[0]
    assert list(w[S.BASE_POS]) == [8.0, 8.0, 2.0]
    assert w[21] == 0.5 and w[19] == 1.0 and w[S.JOINT_VEL].tolist() == [1.0] * 12
    with pytest.raises(UserInputError, match="unknown groups"):
        TrainConfig.from_dict({"state_weights": {"base_speed": 1.0}})


def test_flow_time_power_skews_training_toward_t0(arrays):
    """With p = 2 the sampled flow times have mean 1/3 (E[u^2]), with p = 1 mean 1/2."""
    config = TrainConfig.from_dict({**TINY, "flow_time_power": 2.0})
    seen = []
    model = Trainer.create(config, arrays).model

    class Spy:
        def __getattr__(self, name):
            return getattr(model, name)

        def predict_x1(self, params, z_t, cond, t, x0):
            seen.append(t)
            return z_t, None, None  # only the sampled times matter here

    n = 4096
    batch = {"x0": jnp.tile(arrays["states"][0, 0], (n, 1)), "X1": jnp.tile(arrays["states"][0, 1:17], (n, 1, 1)),
             "cond": jnp.zeros((n, 39))}
    loss_fn(Spy(), jnp.ones((16, 37)), None, batch, jax.random.PRNGKey(1))
    assert float(jnp.mean(seen[0])) == pytest.approx(1 / 3, abs=0.02)


def test_command_error_is_command_minus_body_velocity():
    x = np.zeros(37)
    x[3] = 1.0  # upright, heading +x: body frame = world frame
    x[19:22] = [0.4, -0.1, 0.0]
    x[24] = 0.2  # yaw rate
    c = conditioning(x, 0, np.array([1.0, 0.3, -0.5]))
    assert c[COND_SLICES["command"]].tolist() == [1.0, 0.3, -0.5]
    np.testing.assert_allclose(command_error(c, np), [0.6, 0.4, -0.7], atol=1e-12)
