"""The brax training environment of the expert: gait-conditioned velocity tracking on Φ.

One env step is exactly one step of Φ (`MjxPhysics.step(x, clip(a, -1, 1))`), so the trained policy
acts on the same action map, PD law and substeps as DynaFlow. Foot positions come from forward
kinematics of the resulting state. The env's pipeline_state is the 37-d state itself.

Episodes: a command (v_x, v_y, omega_z) uniform over the spec's ranges, resampled every
`command_resample_steps`; a gait uniform over the spec's gaits; a random clock phase; the keyframe
pose with small joint and velocity noise. In a fraction `gait_switch_episode_prob` of the episodes the
gait switches to another one every U(gait_switch_seconds) s (the clock runs on), and the command is
resampled with such a switch with probability `switch_command_prob`. An episode ends when the base
falls (Go1Config fail thresholds) or the state stops being finite. Rewards are documented in docs/expert.md.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from dynaflow_drake.expert import observations as O
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.physics.mjx_rollout import get_physics
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import JOINT_KINDS, Go1Config

# Keys the env keeps in State.info (the wrappers add their own).
ENV_INFO_KEYS = ("rng", "command", "gait", "phase", "last_action", "feet", "step", "next_switch")


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weight of each reward term (terms in docs/expert.md); the weighted sum is scaled by control_dt."""

    tracking_lin_vel: float = 1.0
    tracking_ang_vel: float = 0.5
    contact_match: float = 0.5
    foot_height: float = 1.0
    lin_vel_z: float = -0.5
    ang_vel_xy: float = -0.05
    orientation: float = -2.0
    base_height: float = -10.0
    torque: float = -1e-4
    joint_vel: float = -1e-4
    action_rate: float = -0.01
    feet_slip: float = -0.1
    hip_pose: float = -0.5


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Command and reward-shaping settings of the training env (episode length is a PPO setting)."""

    command_resample_steps: int = 250
    tracking_sigma_lin: float = 0.25  # (m/s)^2
    tracking_sigma_ang: float = 0.25  # (rad/s)^2
    swing_height: float = 0.08  # m, peak foot clearance mid-swing
    foot_height_sigma: float = 0.05  # m
    contact_height: float = O.CONTACT_HEIGHT
    termination_penalty: float = 1.0  # subtracted (unscaled) on the step the robot falls
    init_joint_noise: float = 0.1  # rad, uniform
    init_velocity_noise: float = 0.2  # m/s and rad/s, uniform on the base twist
    gait_switch_episode_prob: float = 0.75  # fraction of episodes whose gait switches mid-episode; the rest keep one gait
    gait_switch_seconds: tuple[float, float] = (0.5, 3.0)  # time between switches, uniform
    switch_command_prob: float = 0.5  # probability that a switch also resamples the command
    weights: RewardWeights = dataclasses.field(default_factory=RewardWeights)

    def to_dict(self) -> dict:
        """JSON-able form (stored with the trained policy)."""
        return dataclasses.asdict(self)


def sample_command(spec: O.ExpertSpec, key):
    """A command (3,) uniform over the spec's ranges."""
    return jax.random.uniform(key, (3,), minval=jnp.asarray(spec.command_low), maxval=jnp.asarray(spec.command_high))


def switch_delay(env_cfg: EnvConfig, control_dt: float, key):
    """Control steps (>= 1) until the next gait switch, uniform over env_cfg.gait_switch_seconds."""
    lo, hi = env_cfg.gait_switch_seconds
    return jnp.maximum(jnp.round(jax.random.uniform(key, (), minval=lo, maxval=hi) / control_dt), 1).astype(jnp.int32)


def motor_torque(cfg: Go1Config, x, u):
    """The PD torque (12,) of action u at state x (the first substep's torque)."""
    q, qd = x[S.JOINT_POS], x[S.JOINT_VEL]
    tau = cfg.kp * (cfg.action_to_target(u, xp=jnp) - q) - cfg.kd * qd
    lim = jnp.asarray(cfg.torque_limit)
    return jnp.clip(tau, -lim, lim)


def reward_terms(cfg: Go1Config, spec: O.ExpertSpec, env_cfg: EnvConfig, x, u, x1, info, feet1, phase1):
    """Unweighted reward terms (dict of scalars) of the step x --u--> x1 (see docs/expert.md)."""
    fk = O.get_foot_kinematics(cfg)
    cmd = info["command"]
    v = O.heading_velocity(x1)
    lin_err = jnp.sum(jnp.square(cmd[:2] - v[:2]))
    ang_err = jnp.square(cmd[2] - O.yaw_rate(x1))

    foot_phase = O.foot_phases(spec, phase1, info["gait"])
    stance = O.desired_stance(spec, foot_phase)
    h = fk.heights(feet1)
    contact = O.foot_contacts(h, env_cfg.contact_height)
    target_h = env_cfg.swing_height * jnp.sin(jnp.pi * O.swing_progress(spec, foot_phase))
    foot_vel = (feet1[:, :2] - info["feet"][:, :2]) / cfg.control_dt
    hips = jnp.arange(0, S.NU, len(JOINT_KINDS))  # the first joint of each leg
    nominal = jnp.asarray(cfg.nominal_pose)
    return {
        "tracking_lin_vel": jnp.exp(-lin_err / env_cfg.tracking_sigma_lin),
        "tracking_ang_vel": jnp.exp(-ang_err / env_cfg.tracking_sigma_ang),
        "contact_match": jnp.mean(1.0 - jnp.abs(contact - stance)),
        "foot_height": jnp.exp(-jnp.mean(jnp.square(h - target_h)) / env_cfg.foot_height_sigma**2),
        "lin_vel_z": jnp.square(v[2]),
        "ang_vel_xy": jnp.sum(jnp.square(x1[S.BASE_ANGVEL][:2])),
        "orientation": jnp.sum(jnp.square(S.projected_gravity(x1, jnp)[:2])),
        "base_height": jnp.square(x1[2] - _home(cfg)[2]),
        "torque": jnp.sum(jnp.square(motor_torque(cfg, x, u))),
        "joint_vel": jnp.sum(jnp.square(x1[S.JOINT_VEL])),
        "action_rate": jnp.sum(jnp.square(u - info["last_action"])),
        "feet_slip": jnp.sum(contact * jnp.sum(jnp.square(foot_vel), axis=-1)),
        "hip_pose": jnp.sum(jnp.square(x1[S.JOINT_POS][hips] - nominal[hips])),
    }


def total_reward(cfg: Go1Config, env_cfg: EnvConfig, terms: dict, done):
    """max(sum of weighted terms, 0) * control_dt, minus the termination penalty on a fall."""
    w = dataclasses.asdict(env_cfg.weights)
    shaped = sum(w[name] * value for name, value in terms.items())
    return jnp.maximum(shaped, 0.0) * cfg.control_dt - env_cfg.termination_penalty * done


def _home(cfg: Go1Config):
    return jnp.asarray(keyframe_state(cfg), jnp.float32)


class Go1GaitEnv(Env):
    """Gait-conditioned Go1 velocity tracking with Φ as the physics step (unbatched; brax wraps it)."""

    def __init__(self, cfg: Go1Config, spec: O.ExpertSpec = O.ExpertSpec(), env_cfg: EnvConfig = EnvConfig()):
        self.cfg, self.spec, self.env_cfg = cfg, spec, env_cfg
        self.phys = get_physics(cfg, "float32")
        self.feet = O.get_foot_kinematics(cfg)
        self.reward_names = tuple(dataclasses.asdict(env_cfg.weights))

    def reset(self, rng) -> State:
        """A fresh episode from key rng."""
        rng, k_cmd, k_gait, k_phase, k_q, k_v, k_sw, k_delay = jax.random.split(rng, 8)
        e = self.env_cfg
        x = _home(self.cfg)
        x = x.at[S.JOINT_POS].add(jax.random.uniform(k_q, (S.NU,), minval=-e.init_joint_noise, maxval=e.init_joint_noise))
        x = x.at[19:25].add(jax.random.uniform(k_v, (6,), minval=-e.init_velocity_noise, maxval=e.init_velocity_noise))
        info = {
            "rng": rng,
            "command": sample_command(self.spec, k_cmd),
            "gait": jax.random.randint(k_gait, (), 0, len(self.spec.gaits)),
            "phase": jax.random.uniform(k_phase, ()),
            "last_action": jnp.zeros(S.NU),
            "feet": self.feet.positions(x),
            "step": jnp.zeros((), jnp.int32),
            # step of the next gait switch; -1: this episode keeps its gait
            "next_switch": jnp.where(jax.random.uniform(k_sw) < e.gait_switch_episode_prob,
                                     switch_delay(e, self.cfg.control_dt, k_delay), -1),
        }
        metrics = {name: jnp.zeros(()) for name in self.reward_names}
        return State(pipeline_state=x, obs=self._obs(x, info), reward=jnp.zeros(()), done=jnp.zeros(()), metrics=metrics, info=info)

    def step(self, state: State, action) -> State:
        """One control step: Φ(x, clip(action)), rewards, fall test, gait switch and command resampling."""
        info = state.info
        x = state.pipeline_state
        u = jnp.clip(action, -1.0, 1.0)
        x1 = self.phys.step(x, u)
        finite = jnp.all(jnp.isfinite(x1))
        x1 = jnp.where(finite, x1, x)
        feet1 = self.feet.positions(x1)
        phase1 = O.advance_phase(self.spec, info["phase"], info["gait"], self.cfg.control_dt)
        fell = S.failed(x1, self.cfg.fail_height_tracking, self.cfg.fail_min_up_z, jnp)
        done = (fell | ~finite).astype(jnp.float32)
        terms = reward_terms(self.cfg, self.spec, self.env_cfg, x, u, x1, info, feet1, phase1)
        reward = total_reward(self.cfg, self.env_cfg, terms, done)

        rng, k_cmd, k_gait, k_delay, k_with = jax.random.split(info["rng"], 5)
        step = info["step"] + 1
        switch = step == info["next_switch"]
        n_gaits = len(self.spec.gaits)
        gait = jnp.where(switch, (info["gait"] + jax.random.randint(k_gait, (), 1, max(n_gaits, 2))) % n_gaits, info["gait"])
        next_switch = jnp.where(switch, step + switch_delay(self.env_cfg, self.cfg.control_dt, k_delay), info["next_switch"])
        resample = ((step % self.env_cfg.command_resample_steps) == 0) | (
            switch & (jax.random.uniform(k_with) < self.env_cfg.switch_command_prob))
        command = jnp.where(resample, sample_command(self.spec, k_cmd), info["command"])
        info = {**info, "rng": rng, "command": command, "gait": gait, "phase": phase1, "last_action": u, "feet": feet1,
                "step": step, "next_switch": next_switch}
        obs = self._obs(x1, info)
        return state.replace(pipeline_state=x1, obs=obs, reward=jnp.where(finite, reward, -self.env_cfg.termination_penalty),
                             done=done, metrics={**state.metrics, **terms}, info=info)

    def _obs(self, x, info) -> dict:
        state_obs = O.observation(self.spec, self.cfg, x, info["command"], info["gait"], info["phase"], info["last_action"])
        heights = self.feet.heights(info["feet"])
        privileged = jnp.concatenate([state_obs, heights, x[2:3], O.heading_velocity(x)])
        return {"state": state_obs, "privileged_state": privileged}

    @property
    def observation_size(self):
        n = self.spec.obs_dim
        return {"state": (n,), "privileged_state": (n + len(O.LEGS) + 1 + 3,)}

    @property
    def action_size(self) -> int:
        return S.ACTION_DIM

    @property
    def backend(self) -> str:
        return "mjx"


class FullResetWrapper(Wrapper):
    """Auto-reset that starts a genuinely new episode (new command, gait, switch times, phase, noise) when done.

    brax's AutoResetWrapper restores the first state of each env and keeps its info; this one calls the
    env's reset with the env's own key, so every episode is freshly sampled. Wrapper keys (episode
    counters) are kept, as AutoResetWrapper does.
    """

    def step(self, state: State, action) -> State:
        if "steps" in state.info:
            state.info["steps"] = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
        state = state.replace(done=jnp.zeros_like(state.done))
        nstate = self.env.step(state, action)
        fresh = self.env.unwrapped.reset(nstate.info["rng"])
        pick = lambda new, old: jnp.where(nstate.done > 0, new, old)
        info = dict(nstate.info)
        for key in ENV_INFO_KEYS:
            info[key] = jax.tree.map(pick, fresh.info[key], nstate.info[key])
        return nstate.replace(
            pipeline_state=pick(fresh.pipeline_state, nstate.pipeline_state),
            obs=jax.tree.map(pick, fresh.obs, nstate.obs),
            info=info,
        )


def wrap_for_training(env: Env, episode_length: int, action_repeat: int = 1, randomization_fn=None) -> Env:
    """brax `wrap_env_fn`: episode counter, full resets, then vmap (domain randomization is not supported)."""
    if randomization_fn is not None:
        raise NotImplementedError("Go1GaitEnv has no domain randomization")
    return VmapWrapper(FullResetWrapper(EpisodeWrapper(env, episode_length, action_repeat)))
