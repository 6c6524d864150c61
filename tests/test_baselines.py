"""The inverse-dynamics model and the Guidance, Projection and Tracker baselines on a tiny dataset and a tiny Vanilla model."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

from dynaflow_drake import cli
from dynaflow_drake.baselines.guidance import sae_objective
from dynaflow_drake.baselines.id_train import train_inverse_dynamics, transitions
from dynaflow_drake.baselines.inverse_dynamics import IDConfig, check_same_robot, load_inverse_dynamics
from dynaflow_drake.baselines.projection import MATCHED, project_plan, project_transition, vertex_actions
from dynaflow_drake.baselines.stepper import OneStep
from dynaflow_drake.data.dataset import Dataset, dataset_hash, save_dataset
from dynaflow_drake.data.split import split_by_trajectory
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval.methods import Context, MethodSpec, Sampler, parse_method
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.train import Trainer
from dynaflow_drake.physics.mjx_rollout import get_physics
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

H, B = 4, 2
TINY_ID = IDConfig(hidden=(32,), steps=60, batch_size=64, held_out_fraction=0.25)


@pytest.fixture(scope="module")
def id_model(random_action_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("id") / "id"
    held = train_inverse_dynamics(random_action_dataset[0], TINY_ID, out, progress=False)
    return out, held


@pytest.fixture(scope="module")
def vanilla(random_action_dataset, tmp_path_factory):
    """An untrained tiny Vanilla checkpoint (horizon 4): the methods' shapes and equalities need no training."""
    path, ds = random_action_dataset
    config = TrainConfig.from_dict({"model": "small", "method": "vanilla", "horizon": H, "batch_size": 8, "steps": 1,
                                    "held_out_fraction": 0.25})
    trainer = Trainer.create(config, batches.device_arrays(ds, np.arange(len(ds.states)), H))
    out = tmp_path_factory.mktemp("vanilla") / "vanilla"
    trainer.save(out, dataset_hash(path))
    return out


@pytest.fixture(scope="module")
def windows(random_action_dataset):
    _, ds = random_action_dataset
    arrays = batches.device_arrays(ds, np.arange(len(ds.states)), H)
    return {k: np.asarray(v) for k, v in batches.sample_windows(arrays, jax.random.PRNGKey(1), B, H).items()}


@pytest.fixture(scope="module")
def ctx(id_model):
    return Context(B, 1, id_model[0])


def test_one_step_matches_mujoco_c(cfg, home, mid_stride):
    x = np.stack([home, mid_stride, mid_stride])
    u = np.random.default_rng(0).uniform(-1, 1, (3, 12))
    sim = MujocoRollout(cfg)
    np.testing.assert_array_equal(OneStep(cfg)(x, u), np.stack([sim.step(a, b) for a, b in zip(x, u)]))


def test_id_model_held_out_error_is_reported_finite_and_reproducible(random_action_dataset, id_model):
    path, ds = random_action_dataset
    out, held = id_model
    manifest = json.loads((out / "checkpoint.json").read_text())
    assert manifest["kind"] == "dynaflow_inverse_dynamics" and manifest["held_out"] == json.loads(json.dumps(held))
    assert manifest["conventions"]["action_scale"] == list(ds.meta["conventions"]["action_scale"])
    assert all(np.isfinite(held[k]) for k in ("action_rmse", "action_mae"))
    r = held["one_step_residual"]
    assert np.isfinite(r["with_id_action"]["median"]) and r["with_id_action"]["median"] > 0
    assert r["with_recorded_action"]["median"] < 1e-5  # f's own transitions, up to the float32 storage of the states
    # the loaded model gives the recorded error on the held-out trajectories of the same split
    model = load_inverse_dynamics(out)
    _, held_idx = split_by_trajectory(ds, TINY_ID.held_out_fraction, TINY_ID.seed)
    x, xn, u = transitions(ds, held_idx)
    assert held["transitions"] == len(x) and held["trajectories"] == len(held_idx)
    np.testing.assert_allclose(np.sqrt(np.mean((np.asarray(model(x, xn)) - u) ** 2)), held["action_rmse"], rtol=1e-5)


def test_train_id_refuses_state_only_data_in_one_line(random_action_dataset, tmp_path, capsys):
    path, ds = random_action_dataset
    state_only = tmp_path / "state_only.npz"
    save_dataset(state_only, Dataset(ds.states, ds.commands, ds.gait, None, ds.meta))
    assert cli.main(["train-id", "--dataset", str(state_only), "--out", str(tmp_path / "id")]) == 2
    err = capsys.readouterr().err
    assert "needs actions" in err and len(err.strip().splitlines()) == 1


def test_an_id_model_trained_in_another_action_scale_is_for_that_scale(random_action_dataset, tmp_path, cfg):
    gallop = cfg.with_action_scale("gallop")
    train_inverse_dynamics(random_action_dataset[0], dataclasses.replace(TINY_ID, steps=2), tmp_path / "id", progress=False,
                           action_scale="gallop")
    model = load_inverse_dynamics(tmp_path / "id")
    check_same_robot(model, gallop, "here")  # beside gallop-scale flow checkpoints, and refused beside default ones
    with pytest.raises(UserInputError, match="action_scale"):
        check_same_robot(model, cfg, "here")


@pytest.mark.parametrize("kind, has_actions", [("vanilla", False), ("projection", False), ("tracker", True),
                                              pytest.param("guidance", False, marks=pytest.mark.slow)])
def test_each_method_samples_with_the_right_shapes(vanilla, ctx, windows, kind, has_actions):
    sampler = Sampler(kind, MethodSpec(kind, vanilla, "Vanilla"), ctx)
    states, actions = sampler.sample(windows["x0"], windows["cond"], 0)
    assert states.shape == (B, H, 37) and np.isfinite(states).all()
    if has_actions:
        assert actions.shape == (B, H, 12) and np.abs(actions).max() <= 1
    else:
        assert actions is None
    assert sampler.describe()["kind"] == kind


@pytest.mark.slow
def test_guidance_with_scale_zero_is_vanilla_and_a_small_step_lowers_the_objective(cfg, vanilla, ctx, windows):
    van = Sampler("Vanilla", MethodSpec("vanilla", vanilla, "Vanilla"), ctx)
    guided = Sampler("Guidance", MethodSpec("guidance", vanilla, "Vanilla", {"scale": 0.0}), ctx)
    x0, c = windows["x0"], windows["cond"]
    plain, _ = van.sample(x0, c, 0)
    np.testing.assert_allclose(guided._guided(x0, c, 0, 0.0, 1), plain, atol=1e-5)  # the gradient is computed, times 0
    # the guidance step is z - scale * grad G(z) in flow space, so at scale 1 the same compiled sampler shows grad G
    normalize = van.planner.model.state_norm.normalize
    grad = normalize(plain, np) - normalize(guided._guided(x0, c, 0, 1.0, 1), np)
    assert np.abs(grad).max() > 0
    # one guidance step of a size well inside the objective's first-order regime lowers it
    step = get_physics(cfg).step
    G = jax.jit(lambda X: jnp.sum(sae_objective(step, guided.id_model, jnp.asarray(x0), X)))
    scale = 1e-3 * float(G(plain)) / float(np.sum(grad ** 2))
    assert float(G(guided._guided(x0, c, 0, scale, 1))) < float(G(plain))


def test_tracker_states_are_f_of_its_actions(cfg, vanilla, ctx, windows):
    states, actions = Sampler("T", MethodSpec("tracker", vanilla, "Vanilla"), ctx).sample(windows["x0"], windows["cond"], 0)
    replay = MujocoRollout(cfg).rollout(windows["x0"].astype(np.float64), actions)
    np.testing.assert_allclose(states, replay, atol=1e-9)


def test_vertex_actions_are_distinct_corners_then_random_points():
    v = vertex_actions(512, 512, seed=3)
    corners, rand = v[:512], v[512:]
    assert v.shape == (1024, 12) and set(np.unique(corners)) == {-1.0, 1.0}
    assert len({tuple(r) for r in corners}) == 512
    assert (np.abs(rand) < 1).all() and rand.std() > 0.5
    np.testing.assert_array_equal(vertex_actions(512, 512, seed=3), v)
    with pytest.raises(UserInputError):
        vertex_actions(5000, 0)


def test_projection_lies_inside_its_polytope_and_is_its_closest_point(cfg, home, mid_stride):
    step, vertices = OneStep(cfg), vertex_actions(24, 24, seed=0)
    x = np.stack([home, mid_stride])
    target = step(x, np.full((2, 12), 0.2)) + np.random.default_rng(0).normal(0, 0.3, (2, 37))  # off the reachable set
    proj, lam, reach = project_transition(step, x, target, vertices)
    for b in range(2):
        assert lam[b].min() >= 0 and abs(lam[b].sum() - 1) < 1e-12
        # an independent LP: proj is a convex combination of the reachable states
        K = len(vertices)
        lp = linprog(np.zeros(K), A_eq=np.vstack([reach[b].T, np.ones((1, K))]), b_eq=np.append(proj[b], 1.0), bounds=(0, None))
        assert lp.status == 0, lp.message
        # KKT of min |V'λ - v| on the simplex: the gradient is smallest (and equal) on the support of λ
        V = reach[b][:, MATCHED]
        g = V @ (V.T @ lam[b] - target[b, MATCHED])
        support = lam[b] > 1e-9
        assert g[support].max() - g[support].min() < 1e-6 * np.abs(g).max() and g.min() >= g[support].min() - 1e-6 * np.abs(g).max()
    # a reachable target (vertex 5's own next state) is its own projection
    exact = step(x[:1], vertices[5:6])
    np.testing.assert_allclose(project_transition(step, x[:1], exact, vertices)[0][:, MATCHED], exact[:, MATCHED], atol=1e-6)


def test_projected_plan_starts_from_x0_and_chains(cfg, home):
    step, vertices = OneStep(cfg), vertex_actions(8, 8, seed=0)
    plan = np.repeat(home[None, None], 3, axis=1) + 0.05
    out = project_plan(step, home[None], plan, vertices)
    first = project_transition(step, home[None], plan[:, 0], vertices)[0]
    second = project_transition(step, first, plan[:, 1], vertices)[0]
    np.testing.assert_allclose(out[:, 0], first)
    np.testing.assert_allclose(out[:, 1], second)


def test_method_specs_and_mismatches_are_one_line_errors(vanilla, ctx, tmp_path):
    name, spec = parse_method(f"G=guidance:{vanilla},scale=0.5")
    assert name == "G" and spec.kind == "guidance" and spec.option("scale") == 0.5 and spec.checkpoint == vanilla
    for bad, match in [("G=guidance", "expected NAME=KIND"), (f"G=nope:{vanilla}", "method kind"),
                       (f"G=projection:{vanilla},scale=1", "unknown option"), (f"G=guidance:{vanilla},scale=x", "expected a number")]:
        with pytest.raises(UserInputError, match=match):
            parse_method(bad)
    with pytest.raises(UserInputError, match="needs a 'sa' checkpoint"):
        Sampler("S", MethodSpec("sa-rollout", vanilla, "V"), ctx)
    with pytest.raises(UserInputError, match="--id-model"):
        Sampler("T", MethodSpec("tracker", vanilla, "V"), Context(B))
    with pytest.raises(UserInputError, match="not an inverse-dynamics checkpoint"):
        load_inverse_dynamics(vanilla)
