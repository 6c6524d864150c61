"""The Simulation Rollouts generator: an expert walks the Go1 in MJX under random commands.

Each trajectory starts with a gait (uniform over the requested gaits) and a command (v_x, v_y, ω_z)
drawn uniformly from the requested range clipped to the expert's declared range for that gait. Then,
without a command period, with probability change_prob a second command takes over at a random step
in the middle third of the recording; with a command period (A, B), a new command is drawn every U(A, B)
seconds, and at each such resample the gait switches (to another requested gait) with probability
gait_switch_prob. The robot starts at the model's keyframe with small joint offsets, walks
`warmup_seconds` (not recorded), then `seconds` are recorded; with probability standing_start_prob a
trajectory is recorded from the keyframe itself (t = 0).

The expert and Φ's step (dynaflow_drake.physics.mjx_rollout.get_physics(cfg).step, MJX float32,
the function Φ uses) are vmapped over a batch of trajectories and scanned over time under one jit.
Every batch is one chunk file; a manifest records the finished chunks, so a killed run resumes
where it stopped when the same command is run again (the temporary file of an interrupted write is
removed then; every file it names was written whole). The plan (gaits, commands, start state, first
recorded step, the expert's initial carry) of trajectory i depends only on (seed, i).
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import json
import shutil
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from tqdm import tqdm

from dynaflow_drake.data.conditioning import gait_id
from dynaflow_drake.data.dataset import (FORMAT_VERSION, chunk_name, load_dataset, make_meta, npz_bytes, read_manifest,
                                         save_dataset, write_manifest)
from dynaflow_drake.data.generation_spec import GenerationSpec
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import remove_temporaries, write_bytes_atomic
from dynaflow_drake.physics.mjx_rollout import get_physics
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

SIMULATOR = "MuJoCo MJX (impl=jax), float32: dynaflow_drake.physics.mjx_rollout.get_physics(cfg).step, the step of Φ"


def command_ranges(expert, spec: GenerationSpec) -> dict[str, tuple[list[float], list[float]]]:
    """Per gait, the requested range clipped to the expert's declared one: expert.command_range_by_gait[gait]
    if it has that, else expert.command_range (low, high), else the request as it is."""
    out = {}
    for g in spec.gaits:
        declared = getattr(expert, "command_range_by_gait", {}).get(g, getattr(expert, "command_range", None))
        lo, hi = np.asarray(spec.command_low, float), np.asarray(spec.command_high, float)
        if declared is not None:
            lo, hi = np.maximum(lo, declared[0]), np.minimum(hi, declared[1])
        if (lo > hi).any():
            raise UserInputError(f"command range: the request {list(spec.command_low)}..{list(spec.command_high)} does not overlap "
                                 f"expert {expert.name}'s range for {g} {list(declared[0])}..{list(declared[1])}")
        if spec.gait_switch_prob > 0 and not (lo[0] <= spec.gait_switch_vx[1] and hi[0] >= spec.gait_switch_vx[0]):
            raise UserInputError(f"--gait-switch-vx: {list(spec.gait_switch_vx)} does not overlap the v_x range of {g}, "
                                 f"{[float(lo[0]), float(hi[0])]}")
        out[g] = (lo.tolist(), hi.tolist())
    return out


@dataclasses.dataclass(frozen=True)
class Plan:
    """What is simulated for one trajectory: n_warm + n_steps steps, of which n_steps from `start` are recorded."""

    gait: np.ndarray  # (n_warm + n_steps,) gait ids
    commands: np.ndarray  # (n_warm + n_steps, 3)
    x0: np.ndarray  # (37,) start state
    start: int  # first recorded step: n_warm, or 0 for a recording from standing


def plan_trajectory(spec: GenerationSpec, ranges: dict, index: int, n_warm: int, n_steps: int, x_home: np.ndarray,
                    control_dt: float) -> Plan:
    """The Plan of trajectory `index`, from (seed, index) only."""
    rng = np.random.default_rng([spec.seed, index])
    g = rng.integers(len(spec.gaits))
    if spec.command_period is None:
        gaits, commands = _single_change(spec, ranges, rng, g, n_warm, n_steps)
    else:
        gaits, commands = _piecewise(spec, ranges, rng, g, n_warm + n_steps, control_dt)
    x0 = x_home.copy()
    x0[S.JOINT_POS] += rng.uniform(-spec.init_noise, spec.init_noise, S.NU)
    start = 0 if rng.random() < spec.standing_start_prob else n_warm  # drawn last: the draws above are as before
    return Plan(np.array([gait_id(name) for name in spec.gaits], np.int32)[gaits], commands, x0, start)


def _single_change(spec, ranges, rng, g, n_warm, n_steps):
    lo, hi = (np.asarray(r) for r in ranges[spec.gaits[g]])
    first, second = rng.uniform(lo, hi), rng.uniform(lo, hi)
    switch = n_warm + rng.integers(n_steps // 3, max(2 * n_steps // 3, n_steps // 3 + 1))
    change = rng.random() < spec.change_prob
    commands = np.tile(first, (n_warm + n_steps, 1))
    if change:
        commands[switch:] = second
    return np.full(n_warm + n_steps, g), commands


def _piecewise(spec, ranges, rng, g, n, control_dt):
    """Per step (gait index into spec.gaits, command): a new command every U(A, B) s; at a resample, with
    gait_switch_prob, another gait if the last command's v_x lies in gait_switch_vx (the new one is drawn in it too)."""
    gaits, commands = np.empty(n, int), np.empty((n, 3))
    (vx_lo, vx_hi), t = spec.gait_switch_vx, 0
    while t < n:
        lo, hi = (np.array(r) for r in ranges[spec.gaits[g]])
        if (t > 0 and len(spec.gaits) > 1 and vx_lo <= commands[t - 1, 0] <= vx_hi
                and rng.random() < spec.gait_switch_prob):
            g = (g + rng.integers(1, len(spec.gaits))) % len(spec.gaits)  # uniform over the other gaits
            lo, hi = (np.array(r) for r in ranges[spec.gaits[g]])
            lo[0], hi[0] = max(lo[0], vx_lo), min(hi[0], vx_hi)
        length = max(1, int(round(rng.uniform(*spec.command_period) / control_dt)))
        gaits[t:t + length], commands[t:t + length] = g, rng.uniform(lo, hi)
        t += length
    return gaits, commands


@functools.lru_cache(maxsize=8)
def rollout_function(expert, cfg: Go1Config):
    """jit((x0 (B,37), commands (B,S,3), gait (B,S), carry) -> (states (B,S,37), actions (B,S,12))) for this expert."""
    step = jax.vmap(get_physics(cfg, "float32").step)

    def run(x0, commands, gait, carry):
        def body(state, inputs):
            carry, x = state
            carry, u = expert.act(carry, x, *inputs)
            return (carry, step(x, u)), (x, u)

        _, (X, U) = jax.lax.scan(body, (carry, x0), (jnp.swapaxes(commands, 0, 1), jnp.swapaxes(gait, 0, 1)))
        return jnp.swapaxes(X, 0, 1), jnp.swapaxes(U, 0, 1)

    return jax.jit(run)


def initial_carry(expert, seed: int, indices: np.ndarray):
    """The expert's initial carry for trajectories `indices`, each from its own key fold_in(seed, index)."""
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(jnp.asarray(indices))
    carry = jax.vmap(lambda k: expert.init_carry(k, 1))(keys)
    return jax.tree_util.tree_map(lambda a: a[:, 0], carry)


def generate_chunk(expert, cfg: Go1Config, spec: GenerationSpec, ranges: dict, indices: np.ndarray) -> dict[str, np.ndarray]:
    """Arrays of trajectories `indices`, padded to spec.batch so every chunk reuses one compiled function."""
    n_warm, n_steps = spec.steps(cfg)
    home = keyframe_state(cfg)
    plans = [plan_trajectory(spec, ranges, int(i), n_warm, n_steps, home, cfg.control_dt) for i in indices]
    pad = spec.batch - len(indices)
    plans += plans[-1:] * pad
    padded = np.concatenate([indices, np.repeat(indices[-1:], pad)])
    gait = np.stack([p.gait for p in plans])
    commands = np.stack([p.commands for p in plans]).astype(np.float32)
    x0 = np.stack([p.x0 for p in plans]).astype(np.float32)
    X, U = rollout_function(expert, cfg)(jnp.asarray(x0), jnp.asarray(commands), jnp.asarray(gait), initial_carry(expert, spec.seed, padded))
    k = len(indices)
    rows, steps = np.arange(k)[:, None], np.array([p.start for p in plans[:k]])[:, None] + np.arange(n_steps)
    return {"states": np.asarray(X, np.float32)[rows, steps], "commands": commands[rows, steps], "gait": gait[rows, steps],
            "actions": np.asarray(U, np.float32)[rows, steps]}


def generate(out, spec: GenerationSpec, cfg: Go1Config, expert, progress: bool = True) -> Path:
    """Generate (or resume) the dataset at `out`: a chunk directory, or one .npz if out ends in .npz. Returns out.

    `expert`: the policy (`dynaflow_drake.expert.get_expert`) that spec.expert names; the caller builds it, so the
    data layer does not depend on the expert package."""
    out = Path(out)
    spec.check(expert)
    ranges = command_ranges(expert, spec)
    n_warm, n_steps = spec.steps(cfg)
    work = out.with_name(out.name + ".parts") if out.suffix == ".npz" else out
    if work != out and out.exists():
        stored = _npz_generation(out)
        if stored is None or spec.differences(stored):
            raise UserInputError(f"{out}: exists and was not made by this generation; pick a new --out or remove it")
        _finish(out, work)  # a run killed after writing out may have left its chunks
        return out
    remove_temporaries(work)  # of writes a killed run began
    manifest = _start_or_resume(work, spec, cfg, expert, ranges, n_steps)
    done = {c["index"] for c in manifest["chunks"]}
    starts = range(0, spec.trajectories, spec.batch)
    with tqdm(total=spec.trajectories, unit="traj", desc=f"generate {out.name}", disable=not progress) as bar:
        bar.update(sum(min(spec.batch, spec.trajectories - s) for i, s in enumerate(starts) if i in done))
        for i, start in enumerate(starts):
            if i in done:
                continue
            indices = np.arange(start, min(start + spec.batch, spec.trajectories))
            arrays = generate_chunk(expert, cfg, spec, ranges, indices)
            write_bytes_atomic(work / chunk_name(i), npz_bytes(arrays))
            manifest["chunks"].append({"index": i, "file": chunk_name(i), "trajectories": [int(indices[0]), int(indices[-1]) + 1]})
            manifest["chunks"].sort(key=lambda c: c["index"])
            write_manifest(work, manifest)
            bar.update(len(indices))
    manifest["complete"] = True
    write_manifest(work, manifest)
    if work != out:
        save_dataset(out, load_dataset(work, cfg))
        _finish(out, work)
    return out


def _finish(out: Path, work: Path) -> None:
    """Remove out.npz's chunk folder and the temporary files a killed write of out.npz left beside it."""
    shutil.rmtree(work, ignore_errors=True)
    remove_temporaries(out.parent, out.name)


def _start_or_resume(work: Path, spec: GenerationSpec, cfg: Go1Config, expert, ranges: dict, n_steps: int) -> dict:
    if (work / "manifest.json").is_file():
        manifest = read_manifest(work)
        diff = spec.differences(manifest.get("spec"))
        if diff:
            raise UserInputError(f"{work}: holds a generation with other settings ({', '.join(diff)}); "
                                 "rerun with the same arguments to resume, or pick a new --out")
        return manifest
    if work.exists() and any(work.iterdir()):
        raise UserInputError(f"{work}: exists and is not a dataset being generated; pick a new --out")
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    meta = make_meta(cfg, seed=spec.seed, source="dynaflow data generate", expert=getattr(expert, "name", spec.expert),
                     precision="float32", created_at=now, simulator=SIMULATOR, expert_spec=spec.expert,
                     gaits=list(spec.gaits), command_ranges=ranges, generation=spec.to_dict(),
                     versions={"jax": jax.__version__, "mujoco": _mujoco_version()})
    manifest = {"format_version": FORMAT_VERSION, "spec": spec.to_dict(), "meta": meta, "chunks": [],
                "n_trajectories": spec.trajectories, "n_steps": n_steps, "complete": False}
    work.mkdir(parents=True, exist_ok=True)
    write_manifest(work, manifest)
    return manifest


def _npz_generation(path: Path) -> dict | None:
    """meta.generation of an existing dataset file (reads only its metadata), None if it has none."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"][0])).get("generation")
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def _mujoco_version() -> str:
    return mujoco.__version__
