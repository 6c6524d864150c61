"""The expert's brax env: Φ semantics, observation layout, reward terms, contact schedule, resets."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from dynaflow_drake.expert import observations as O  # noqa: E402
from dynaflow_drake.eval.sae import reached_states  # noqa: E402
from dynaflow_drake.expert.env import EnvConfig, Go1GaitEnv, RewardWeights, reward_terms, wrap_for_training  # noqa: E402
from dynaflow_drake.physics.mjx_rollout import jitted_rollout  # noqa: E402
from dynaflow_drake.robot import state as S  # noqa: E402

H = 12
# float32 rounding of separately compiled programs (measured on CPU: relative ~1e-6 per step, ~2e-5 after 12 steps).
ONE_STEP_RTOL = 2e-5
TRAJECTORY_RTOL = 2e-4


@pytest.fixture(scope="module")
def env(cfg):
    return Go1GaitEnv(cfg)


@pytest.fixture(scope="module")
def env_fns(env):
    return jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope="module")
def env_rollout(env, env_fns, mid_stride):
    """H env steps from mid_stride with actions partly outside [-1, 1]."""
    reset, step = env_fns
    U = np.random.default_rng(0).uniform(-1.5, 1.5, (H, 12)).astype(np.float32)
    state = reset(jax.random.PRNGKey(3))
    state = state.replace(pipeline_state=jnp.asarray(mid_stride, jnp.float32))
    states = []
    for u in U:
        state = step(state, jnp.asarray(u))
        states.append(state)
    return U, states


def test_env_step_is_phi(cfg, mid_stride, env_rollout):
    U, states = env_rollout
    X_env = np.stack([np.asarray(s.pipeline_state) for s in states])
    U_phi = jnp.asarray(np.clip(U, -1, 1))
    # Step by step: Φ applied to each env state gives the next env state (the env clips actions to [-1, 1]).
    X_prev = jnp.asarray(np.concatenate([mid_stride[None], X_env[:-1]]), jnp.float32)
    X_one = reached_states(cfg, X_prev, U_phi)  # f in the SAE solver's chunks: a compile the suite shares
    # Whole trajectory: the same, up to float32 rounding amplified over H contact steps.
    X_phi = np.asarray(jitted_rollout(cfg, batched=False)(jnp.asarray(mid_stride, jnp.float32), U_phi))
    assert X_env.shape == X_phi.shape == X_one.shape == (H, 37)
    for group, sl in S.GROUPS.items():
        scale = 1.0 + np.abs(X_env[:, sl]).max()
        assert np.abs(X_env[:, sl] - X_one[:, sl]).max() < ONE_STEP_RTOL * scale, group
        assert np.abs(X_env[:, sl] - X_phi[:, sl]).max() < TRAJECTORY_RTOL * scale, group
    assert np.abs(X_env[-1, :3] - mid_stride[:3]).max() > 1e-3, "the actions should move the robot"
    assert np.abs(U).max() > 1.0, "some actions should need clipping"


def test_observation_layout(cfg, env, env_rollout):
    U, states = env_rollout
    spec = env.spec
    assert spec.obs_dim == 58 and [n for n, _ in O.obs_layout(spec)][0] == "gravity"
    s = states[-1]
    obs = np.asarray(s.obs["state"])
    assert obs.shape == (spec.obs_dim,) and s.obs["privileged_state"].shape == env.observation_size["privileged_state"]
    blocks, i = {}, 0
    for name, n in O.obs_layout(spec):
        blocks[name] = obs[i: i + n]
        i += n
    x = np.asarray(s.pipeline_state)
    np.testing.assert_allclose(blocks["gravity"], S.projected_gravity(x), atol=1e-5)
    np.testing.assert_allclose(blocks["joint_pos"], x[S.JOINT_POS] - np.asarray(cfg.nominal_pose), atol=1e-6)
    np.testing.assert_allclose(blocks["last_action"], np.clip(U[-1], -1, 1), atol=1e-6)
    np.testing.assert_allclose(blocks["command"], s.info["command"], atol=1e-6)
    assert blocks["gait"].tolist() == [1.0 * (k == int(s.info["gait"])) for k in range(len(spec.gaits))]
    phases = np.mod(float(s.info["phase"]) + np.asarray(spec.phase_offsets[int(s.info["gait"])]), 1.0)
    np.testing.assert_allclose(blocks["clock"], np.concatenate([np.sin(2 * np.pi * phases), np.cos(2 * np.pi * phases)]), atol=1e-5)


def test_clock_advances_by_gait_frequency(cfg, env, env_rollout):
    _, states = env_rollout
    g = int(states[0].info["gait"])
    dphase = np.mod(float(states[1].info["phase"]) - float(states[0].info["phase"]), 1.0)
    assert dphase == pytest.approx(env.spec.frequency_hz[g] * cfg.control_dt, abs=1e-6)


def test_reward_terms_finite_and_complete(env_rollout):
    _, states = env_rollout
    names = set(dataclasses.asdict(RewardWeights()))
    for s in states:
        assert names <= set(s.metrics)
        assert all(np.isfinite(float(s.metrics[k])) for k in names)
        assert np.isfinite(float(s.reward))
    assert float(states[-1].metrics["action_rate"]) > 0


def test_contact_schedule_reward_prefers_matching_contacts(cfg, env, mid_stride, home):
    """mid_stride has FR and RL in the air: a trot phase with that diagonal in swing beats the opposite phase."""
    spec, e = env.spec, EnvConfig()
    trot = jnp.asarray(spec.gaits.index("trot"))
    x, u = jnp.asarray(home, jnp.float32), jnp.zeros(12)
    x1 = jnp.asarray(mid_stride, jnp.float32)

    @jax.jit  # one compile for both phases (eager, every op would compile on its own)
    def terms(phase):
        feet = O.get_foot_kinematics(cfg).positions(x1)
        info = {"command": jnp.zeros(3), "gait": trot, "last_action": jnp.zeros(12), "feet": feet}
        return reward_terms(cfg, spec, e, x, u, x1, info, feet, phase)

    swing = 0.5 * (1 + spec.duty)  # FR/RL mid-swing, FL/RR mid-stance
    match, other = terms(jnp.asarray(swing)), terms(jnp.asarray(swing - 0.5))
    assert float(match["contact_match"]) == 1.0
    assert float(other["contact_match"]) == 0.0
    assert float(match["foot_height"]) > float(other["foot_height"])


@pytest.mark.slow
def test_fall_ends_episode_and_reset_samples_a_new_one(cfg, env, home):
    wrapped = wrap_for_training(env, episode_length=50)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    state = wrapped.reset(keys)
    fallen = np.array(home)
    fallen[2] = 0.5 * cfg.fail_height_tracking
    x0 = jnp.stack([jnp.asarray(fallen, jnp.float32), state.pipeline_state[1]])
    state = state.replace(pipeline_state=x0)
    nstate = jax.jit(wrapped.step)(state, jnp.zeros((2, 12)))
    assert nstate.done.tolist() == [1.0, 0.0]
    assert float(nstate.reward[0]) == pytest.approx(-EnvConfig().termination_penalty)
    # The fallen env restarts near the keyframe with a freshly sampled episode; the other keeps going.
    assert abs(float(nstate.pipeline_state[0, 2]) - home[2]) < 0.02
    assert int(nstate.info["step"][0]) == 0 and int(nstate.info["step"][1]) == 1
    assert not np.allclose(nstate.info["command"][0], state.info["command"][0])


def test_gait_switches_at_its_step_and_episodes_without_switches_keep_their_gait(cfg, env, env_fns, home):
    reset, step = env_fns
    lo, hi = (round(s / cfg.control_dt) for s in EnvConfig().gait_switch_seconds)
    state = reset(jax.random.PRNGKey(5))
    state = state.replace(pipeline_state=jnp.asarray(home, jnp.float32))
    for next_switch in (2, -1):
        s = state.replace(info={**state.info, "next_switch": jnp.asarray(next_switch, jnp.int32)})
        gaits, pending = [int(s.info["gait"])], []
        for _ in range(3):
            s = step(s, jnp.zeros(12))
            gaits.append(int(s.info["gait"]))
            pending.append(int(s.info["next_switch"]))
        if next_switch == -1:
            assert gaits == [gaits[0]] * 4 and pending == [-1] * 3
        else:
            assert gaits[:2] == [gaits[0]] * 2 and gaits[2:] == [1 - gaits[0]] * 2, gaits
            assert pending[0] == 2 and 2 + lo <= pending[1] == pending[2] <= 2 + hi


def test_reset_draws_switching_and_single_gait_episodes(env):
    keys = jax.random.split(jax.random.PRNGKey(0), 400)
    first = np.asarray(jax.jit(jax.vmap(env.reset))(keys).info["next_switch"])
    lo, hi = (round(s / env.cfg.control_dt) for s in env.env_cfg.gait_switch_seconds)
    switching = first > 0
    assert abs(switching.mean() - env.env_cfg.gait_switch_episode_prob) < 0.07
    assert np.all(first[~switching] == -1) and lo <= first[switching].min() and first[switching].max() <= hi
