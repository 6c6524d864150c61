"""Does an expert switch gait cleanly mid-stride? Trot -> bound -> trot at a constant command, in MJX.

Episodes start at the keyframe (random clock phases, ±0.02 rad joint noise) and hold one command; the gait
switches at `--switch-at` seconds. The same episodes with one gait throughout are the reference. Printed per
time bin around each switch: falls, heading-frame v_x (mean, RMSE against the command) and the contact-pattern
score (dynaflow_drake.expert.evaluate) of the gait in force, then a table of falls per speed. Several speeds share
one compiled rollout. docs/expert.md reports the shipped policy's runs:

    .venv/bin/python benchmarks/gait_switch.py --episodes 64 --vx -1 -0.5 0 0.5 1 1.5 2 [--expert PATH] [--json OUT]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.generate import initial_carry, rollout_function
from dynaflow_drake.data.generation_spec import resolve_expert
from dynaflow_drake.expert import get_expert
from dynaflow_drake.expert import observations as O
from dynaflow_drake.expert.evaluate import contact_pattern_score
from dynaflow_drake.jax_setup import enable_compilation_cache
from dynaflow_drake.machine import machine_info
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1

BINS = (-0.5, 0.0, 0.2, 0.4, 0.6, 1.0, 1.5)  # seconds relative to a switch


def run(expert, gaits_per_step: np.ndarray, command, episodes: int, seed: int):
    """States (E, T, 37) and foot contacts (E, T, 4) after each action, for one gait sequence (T,)."""
    rng = np.random.default_rng(seed)
    x0 = np.repeat(keyframe_state(GO1)[None], episodes, 0)
    x0[:, S.JOINT_POS] += rng.uniform(-0.02, 0.02, (episodes, S.NU))
    steps = len(gaits_per_step)
    gait = np.repeat(gaits_per_step[None], episodes, 0).astype(np.int32)
    cmd = np.broadcast_to(np.asarray(command, np.float32), (episodes, steps, 3))
    X, _ = rollout_function(expert, GO1)(jnp.asarray(x0, jnp.float32), jnp.asarray(cmd), jnp.asarray(gait),
                                         initial_carry(expert, seed, np.arange(episodes)))
    X = np.asarray(X)[:, 1:]  # the state after each action but the last
    fk = O.get_foot_kinematics(GO1)
    heights = np.asarray(jax.jit(jax.vmap(lambda x: fk.heights(fk.positions(x))))(jnp.asarray(X.reshape(-1, 37))))
    return X, heights.reshape(X.shape[0], X.shape[1], 4) < O.CONTACT_HEIGHT


def bin_rows(X, contacts, gait_seq, t_switch: float, command, dt: float) -> list[dict]:
    """Per time bin around t_switch: v_x mean / RMSE and the contact score of the gait in force."""
    t = (np.arange(X.shape[1]) + 1) * dt - t_switch
    alive = ~np.logical_or.accumulate(S.failed(X, GO1.fail_height_tracking, GO1.fail_min_up_z), axis=1)
    vx = np.asarray(O.heading_velocity(jnp.asarray(X)))[..., 0]
    rows = []
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        sel = (t >= lo) & (t < hi)
        m = alive & sel[None]
        err = (vx - command[0])[m]
        g = GAITS[gait_seq[sel][-1]]
        rows.append({"bin_s": [lo, hi], "gait": g, "vx_mean": float(vx[m].mean()), "vx_rmse": float(np.sqrt(np.mean(err**2))),
                     "contact_score": contact_pattern_score(contacts, g, m)})
    return rows


def speed_report(expert, vx: float, episodes: int, switch_at, seconds: float, seed: int) -> dict:
    """Falls and per-bin rows of the switched and the single-gait episodes at one forward speed (printed as it goes)."""
    dt, steps = GO1.control_dt, int(round(seconds / GO1.control_dt))
    trot, bound = GAITS.index("trot"), GAITS.index("bound")
    t = np.arange(steps) * dt
    switched = np.where((t >= switch_at[0]) & (t < switch_at[1]), bound, trot)
    command = (vx, 0.0, 0.0)
    report = {"command": command}
    for name, seq in (("trot-bound-trot", switched), ("trot only", np.full(steps, trot)), ("bound only", np.full(steps, bound))):
        X, contacts = run(expert, seq, command, episodes, seed)
        down = S.failed(X, GO1.fail_height_tracking, GO1.fail_min_up_z)
        fell = down.any(axis=1)
        fall_s = sorted(float((np.argmax(d) + 1) * dt) for d in down[fell])
        gait_after = seq[:-1]  # gait in force when each recorded state was reached
        report[name] = {"falls": int(fell.sum()), "fall_times_s": fall_s, "min_height": float(X[..., 2].min()),
                        "switches": {f"{s:g} s": bin_rows(X, contacts, gait_after, s, command, dt) for s in switch_at}}
        print(f"\nv_x {vx:g} m/s, {name}: {int(fell.sum())}/{episodes} fell (at {', '.join(f'{s:.2f}' for s in fall_s) or '-'} s), "
              f"min base height {X[..., 2].min():.3f} m")
        for s, rows in report[name]["switches"].items():
            print(f"  around t = {s}:  bin (s)        gait    v_x mean  v_x RMSE  contact score")
            for r in rows:
                lo, hi = r["bin_s"]
                print(f"  {'':16}[{lo:+.1f}, {hi:+.1f})  {r['gait']:<6} {r['vx_mean']:>8.3f}  {r['vx_rmse']:>8.3f}  {r['contact_score']:>9.3f}")
    return report


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--expert", default="ppo")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--vx", type=float, nargs="+", default=[1.5], help="forward speeds (m/s), one run each")
    p.add_argument("--switch-at", type=float, nargs=2, default=(2.0, 4.0), help="seconds of the two switches")
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the report here")
    a = p.parse_args()
    enable_compilation_cache()
    expert = get_expert(resolve_expert(a.expert), GO1)
    report = {"expert": expert.name, "episodes": a.episodes, "switch_at": list(a.switch_at), "machine": machine_info(),
              "speeds": {f"{vx:g}": speed_report(expert, vx, a.episodes, a.switch_at, a.seconds, a.seed) for vx in a.vx}}
    print(f"\n{expert.name}: falls of {a.episodes} episodes per speed")
    print(f"  {'v_x (m/s)':<10}{'trot-bound-trot':>17}{'trot only':>11}{'bound only':>12}")
    for vx, r in report["speeds"].items():
        print(f"  {vx:<10}{r['trot-bound-trot']['falls']:>17}{r['trot only']['falls']:>11}{r['bound only']['falls']:>12}")
    if a.json:
        from dynaflow_drake.io import write_json_atomic

        write_json_atomic(a.json, report)


if __name__ == "__main__":
    main()
