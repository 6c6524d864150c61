"""Which simulator for the expert's training on a CPU? Steps/s of the MJX brax env against MuJoCo C.

MJX: the training env (`Go1GaitEnv` in its training wrappers, rewards and foot kinematics included), a batch of
envs stepped 20 times per jit call with random actions. MuJoCo C: `mujoco.rollout` with one thread per core,
one control step (cfg.substeps physics steps) per call, physics only (no rewards, no policy). Figures, no
assertions; docs/expert.md reports them.

    .venv/bin/python benchmarks/expert_sim_speed.py [--batch 256] [--seconds 30]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from dynaflow_drake.physics.model import keyframe_state, load_model
from dynaflow_drake.robot.config import GO1

UNROLL = 20  # env steps per jit call, as in a PPO unroll


def mjx_env_steps_per_s(batch: int, seconds: float) -> tuple[float, float]:
    """(env steps/s, compile + first call s) of the batched MJX training env."""
    import jax

    from dynaflow_drake.expert.env import Go1GaitEnv, wrap_for_training
    from dynaflow_drake.jax_setup import enable_compilation_cache

    enable_compilation_cache()
    env = wrap_for_training(Go1GaitEnv(GO1), episode_length=500)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), batch))

    @jax.jit
    def unroll(s, key):
        def body(s, k):
            return env.step(s, 0.3 * jax.random.normal(k, (batch, 12))), ()

        return jax.lax.scan(body, s, jax.random.split(key, UNROLL))[0]

    t = time.perf_counter()
    state = jax.block_until_ready(unroll(state, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - t
    calls, t = 0, time.perf_counter()
    while time.perf_counter() - t < seconds:
        state = jax.block_until_ready(unroll(state, jax.random.PRNGKey(calls)))
        calls += 1
    return calls * UNROLL * batch / (time.perf_counter() - t), compile_s


def mujoco_c_steps_per_s(batch: int, seconds: float, threads: int) -> float:
    """Control steps/s of MuJoCo C's threaded rollout, one control step per call."""
    import mujoco
    from mujoco import rollout

    m = load_model(GO1)
    data = [mujoco.MjData(m) for _ in range(threads)]
    d0 = mujoco.MjData(m)
    x0 = keyframe_state(GO1)
    d0.qpos[:], d0.qvel[:] = x0[:19], x0[19:]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d0, s0, spec)
    states = np.repeat(s0[None], batch, 0)
    rng = np.random.default_rng(0)
    calls, t = 0, time.perf_counter()
    with rollout.Rollout(nthread=threads) as r:
        while time.perf_counter() - t < seconds:
            ctrl = np.repeat(GO1.action_to_target(0.3 * rng.standard_normal((batch, 12)))[:, None], GO1.substeps, 1)
            states = r.rollout(m, data, states, ctrl, nstep=GO1.substeps)[0][:, -1]
            calls += 1
    return calls * batch / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--seconds", type=float, default=30.0)
    a = p.parse_args()
    threads = os.cpu_count() or 1
    print(f"load average before: {os.getloadavg()[0]:.2f}; {threads} cores, batch {a.batch}, "
          f"{GO1.substeps} substeps of {GO1.timestep} s per control step")
    c = mujoco_c_steps_per_s(a.batch, a.seconds, threads)
    print(f"MuJoCo C rollout ({threads} threads, physics only): {c:,.0f} control steps/s")
    mjx, compile_s = mjx_env_steps_per_s(a.batch, a.seconds)
    print(f"MJX brax env (rewards and kinematics included): {mjx:,.0f} env steps/s (compile {compile_s:.0f} s)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
