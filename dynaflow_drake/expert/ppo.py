"""Train the expert with brax's PPO on the Φ env and write the policy file and training curve.

brax is imported here only (the `expert` extra). Outputs in the run folder: expert_policy.npz
(rewritten after every evaluation, so a run cut short still leaves its latest policy),
training_curve.json, training_curve.png and train_state.npz (brax's params and the progress at the latest
evaluation: `resume=True` continues from it). A run may start from a policy file (`init_from`: a fine-tune).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert import observations as O
from dynaflow_drake.expert.policy import ACTIVATIONS, POLICY_FILE, PolicyWeights, check_conventions, read_policy, save_policy
from dynaflow_drake.expert.train_state import TRAIN_STATE, load_state, params_from_policy, save_state
from dynaflow_drake.io import png_bytes, write_bytes_atomic, write_json_atomic
from dynaflow_drake.machine import machine_info
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot.config import Go1Config

CURVE_JSON = "training_curve.json"
CURVE_PNG = "training_curve.png"
INIT_COUNT = 1_000_000  # samples the observation statistics of an --init-from policy weigh at the start of a fine-tune


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """brax PPO settings plus the network shapes and a wall-clock budget."""

    num_timesteps: int
    num_envs: int
    batch_size: int
    num_minibatches: int
    unroll_length: int
    num_updates_per_batch: int
    num_evals: int
    num_eval_envs: int
    episode_length: int
    policy_hidden: tuple[int, ...]
    value_hidden: tuple[int, ...]
    activation: str = "swish"
    discounting: float = 0.97
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-2
    max_grad_norm: float = 1.0
    clipping_epsilon: float = 0.2
    gae_lambda: float = 0.95
    max_minutes: float | None = None  # wall-clock budget: stop at the last evaluation that fits in it

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS = {
    # One H100, ~7 min: the batch layout of mujoco_playground's Go1 joystick PPO (8192 envs, minibatches of
    # 256 x 20-step unrolls, 4 updates per batch). The wall-clock budget ends the run; num_timesteps is a cap.
    "gpu": PPOConfig(num_timesteps=300_000_000, num_envs=8192, batch_size=256, num_minibatches=32, unroll_length=20,
                     num_updates_per_batch=4, num_evals=21, num_eval_envs=256, episode_length=500,
                     policy_hidden=(512, 256, 128), value_hidden=(512, 256, 128), max_minutes=7.0),
    # A fine-tune on a 2-core CPU (hours, --init-from the shipped policy): the gpu layout's minibatch size and SGD
    # steps per environment step with 256 envs, evaluations every ~2 M steps, and a third of its learning rate,
    # since the value network starts fresh.
    "cpu": PPOConfig(num_timesteps=60_000_000, num_envs=256, batch_size=256, num_minibatches=8, unroll_length=20,
                     num_updates_per_batch=4, num_evals=31, num_eval_envs=128, episode_length=500,
                     policy_hidden=(512, 256, 128), value_hidden=(512, 256, 128), learning_rate=1e-4, max_minutes=120.0),
    # A 1-3 min CPU smoke run (one training epoch): the whole pipeline, no useful policy.
    "cpu-tiny": PPOConfig(num_timesteps=1_000, num_envs=8, batch_size=8, num_minibatches=2, unroll_length=10,
                          num_updates_per_batch=1, num_evals=2, num_eval_envs=4, episode_length=40,
                          policy_hidden=(32, 32), value_hidden=(32, 32)),
}


def preset(name: str) -> PPOConfig:
    """A named PPOConfig, with a clear error for unknown names."""
    if name not in PRESETS:
        raise UserInputError(f"--config: expected one of {sorted(PRESETS)}, got {name!r}")
    return PRESETS[name]


def _policy_weights(params, meta: dict) -> PolicyWeights:
    """PolicyWeights from brax's (normalizer, policy, value) params."""
    normalizer, policy = params[0], params[1]
    layers = policy["params"]
    names = sorted(layers, key=lambda n: int(n.split("_")[-1]))
    return PolicyWeights(
        kernels=tuple(np.asarray(layers[n]["kernel"]) for n in names),
        biases=tuple(np.asarray(layers[n]["bias"]) for n in names),
        obs_mean=np.asarray(normalizer.mean["state"]), obs_std=np.asarray(normalizer.std["state"]),
        meta=meta,
    )


def _plot_curve(path: Path, curve: list[dict]) -> None:
    import matplotlib  # matplotlib: only when the curve is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the curve is drawn

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = [c["steps"] for c in curve]
    mean = np.array([c["eval_reward"] for c in curve])
    std = np.array([c["eval_reward_std"] for c in curve])
    ax.plot(steps, mean, marker="o")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("eval episode reward")
    ax.set_title("expert PPO training")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    write_bytes_atomic(path, png_bytes(fig))


def _install_jax_compat() -> None:
    """brax 0.14 calls jax.device_put_replicated, removed in jax 0.10 (google/brax#671): provide the
    drop-in replacement from JAX's pmap migration guide when it is missing."""
    if hasattr(jax, "device_put_replicated"):
        return

    def device_put_replicated(x, devices):
        sharding = NamedSharding(Mesh(np.array(devices), ("replica",)), PartitionSpec("replica"))
        return jax.tree.map(lambda y: jax.device_put(jnp.stack([jnp.asarray(y)] * len(devices)), sharding), x)

    jax.device_put_replicated = device_put_replicated


class _Budget(Exception):
    """Raised from the progress callback when the wall-clock budget is spent."""


def _settings(ppo: PPOConfig, env_cfg, spec: O.ExpertSpec, seed: int) -> dict:
    """What a resumed run must share with the run it continues (as JSON; the budget and step cap may differ)."""
    return json.loads(json.dumps({"ppo_config": {**ppo.to_dict(), "max_minutes": None, "num_timesteps": None}, "env_config": env_cfg.to_dict(),
                                  "spec": spec.to_dict(), "seed": seed}))


def _epoch_steps(ppo: PPOConfig) -> int:
    """Environment steps between two evaluations, as brax rounds them."""
    per_step = ppo.batch_size * ppo.unroll_length * ppo.num_minibatches
    return int(np.ceil(ppo.num_timesteps / (max(ppo.num_evals - 1, 1) * per_step))) * per_step


def network_factory(ppo: PPOConfig):
    """brax's PPO network factory for the config: policy on the observation, value on the privileged one."""
    from brax.training.agents.ppo import networks as ppo_networks  # brax: the optional `expert` extra

    return functools.partial(
        ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=ppo.policy_hidden, value_hidden_layer_sizes=ppo.value_hidden,
        activation=ACTIVATIONS[ppo.activation], policy_obs_key="state", value_obs_key="privileged_state")


def template(env, factory, seed: int):
    """brax's (normalizer, policy, value) params at initialisation: the tree a state or policy file is read into."""
    from brax.training.acme import running_statistics, specs  # brax: the optional `expert` extra

    nets = factory(env.observation_size, env.action_size, preprocess_observations_fn=running_statistics.normalize)
    shapes = {k: specs.Array(v, jnp.dtype("float32")) for k, v in env.observation_size.items()}
    k_policy, k_value = jax.random.split(jax.random.PRNGKey(seed))
    return running_statistics.init_state(shapes), nets.policy_network.init(k_policy), nets.value_network.init(k_value)


def _start(out: Path, cfg: Go1Config, template, settings: dict, init_from, resume: bool):
    """(restore params or None, progress, curve) of a new run, a fine-tune from init_from, or a resumed run."""
    state_path = out / TRAIN_STATE
    if resume:
        if init_from is not None:
            raise UserInputError("--init-from: a resumed run continues from its own state; leave --init-from out")
        if not state_path.is_file():
            raise UserInputError(f"--resume: {state_path} not found (no training run to continue in {out})")
        params, progress = load_state(state_path, template)
        diff = sorted(k for k, v in settings.items() if progress["settings"].get(k) != v)
        if diff:
            raise UserInputError(f"--resume: {out} was trained with other settings ({', '.join(diff)}); pass the same --config, --seed and --reward-weight")
        return params, progress, json.loads((out / CURVE_JSON).read_text())["curve"]
    if state_path.exists():
        raise UserInputError(f"{out}: holds a training run; pass --resume to continue it, or pick a new --out")
    params, source = _init_params(init_from, cfg, template, settings) if init_from is not None else (None, None)
    progress = {"settings": settings, "init_from": source, "env_steps": 0, "wall_s": 0.0, "cpu_s": 0.0, "segments": 0}
    return params, progress, []


def _init_params(init_from, cfg: Go1Config, template, settings: dict):
    """(brax params, provenance) to start from: a run's training state (a train_state.npz or a run folder holding
    one: policy, value net and statistics) or a policy file (a fresh value net). Gaits, clock and activation must match."""
    path = Path(init_from)
    state = path / TRAIN_STATE if path.is_dir() else path
    if state.name == TRAIN_STATE and state.is_file():
        params, progress = load_state(state, template)
        spec, activation = progress["settings"]["spec"], progress["settings"]["ppo_config"]["activation"]
        source = {"path": str(state), **{k: progress[k] for k in ("env_steps", "wall_s", "cpu_s", "init_from")}}
    else:
        weights = read_policy(path)
        with warnings.catch_warnings():  # a fine-tune on changed model files is the point: only conventions must match
            warnings.simplefilter("ignore")
            check_conventions(weights.meta, cfg, str(path))
        spec, activation = weights.meta["spec"], weights.meta.get("activation")
        params = params_from_policy(template, weights, INIT_COUNT, str(path))
        source = {"path": str(path), "model_hash": weights.meta.get("model_hash"),
                  "env_steps": weights.meta.get("training", {}).get("env_steps")}
    if spec != settings["spec"] or activation != settings["ppo_config"]["activation"]:
        raise UserInputError(f"--init-from {init_from}: its gaits, clock, command range or activation differ from the run's")
    return params, source


def train(out: Path, cfg: Go1Config, ppo: PPOConfig, seed: int = 0, spec: O.ExpertSpec = O.ExpertSpec(),
          env_cfg=None, init_from=None, resume: bool = False, log=print) -> dict:
    """Train with brax PPO (from scratch, from the policy file init_from, or resuming the run in out); write the
    policy file, training curve and training state to out; return a summary dict."""
    from brax.training.agents.ppo import train as ppo_train  # brax: the optional `expert` extra

    from dynaflow_drake.expert.env import EnvConfig, Go1GaitEnv, wrap_for_training  # brax: the optional `expert` extra

    if ppo.activation not in ACTIVATIONS:
        raise UserInputError(f"PPOConfig.activation: expected one of {sorted(ACTIVATIONS)}, got {ppo.activation!r}")
    _install_jax_compat()
    env_cfg = env_cfg or EnvConfig()
    out = Path(out)
    env = Go1GaitEnv(cfg, spec, env_cfg)
    factory = network_factory(ppo)
    settings = _settings(ppo, env_cfg, spec, seed)
    restore, progress, curve = _start(out, cfg, template(env, factory, seed), settings, init_from, resume)
    out.mkdir(parents=True, exist_ok=True)
    done, segment = progress["env_steps"], progress["segments"]
    base_meta = {
        "obs_version": O.OBS_VERSION, "obs_layout": [list(b) for b in O.obs_layout(spec)], "spec": spec.to_dict(),
        "go1_config": cfg.to_dict(), "model_hash": model_hash(cfg), "activation": ppo.activation,
        "policy_hidden": list(ppo.policy_hidden), "env_config": env_cfg.to_dict(), "ppo_config": ppo.to_dict(), "seed": seed,
        "machine": machine_info(), "init_from": progress["init_from"],
    }
    t0, c0 = time.perf_counter(), time.process_time()
    latest: dict = {}

    def training_meta(step, complete):
        return {"env_steps": done + int(step), "wall_s": progress["wall_s"] + time.perf_counter() - t0,
                "cpu_s": progress["cpu_s"] + time.process_time() - c0, "segments": segment + 1, "complete": complete}

    def on_params(step, make_policy, params):
        meta = {**base_meta, "training": training_meta(step, False)}
        save_policy(out / POLICY_FILE, _policy_weights(params, meta))
        latest.update(step=done + int(step), params=params, meta=meta)

    def on_progress(step, metrics):
        elapsed = time.perf_counter() - t0
        interval, latest["last_eval_s"] = elapsed - latest.get("last_eval_s", elapsed), elapsed
        if step == 0 and done > 0:
            return  # the resumed run's first evaluation repeats the last one recorded
        row = {"steps": done + int(step), "elapsed_s": progress["wall_s"] + elapsed,
               "eval_reward": float(metrics.get("eval/episode_reward", np.nan)),
               "eval_reward_std": float(metrics.get("eval/episode_reward_std", np.nan)),
               "eval_episode_length": float(metrics.get("eval/avg_episode_length", np.nan)),
               "train_sps": float(metrics.get("training/sps", np.nan)),
               "terms": {k.removeprefix("eval/episode_"): float(v) for k, v in metrics.items()
                         if k.startswith("eval/episode_") and not k.endswith("_std") and k != "eval/episode_reward"}}
        curve.append(row)
        write_json_atomic(out / CURVE_JSON, {"curve": curve, "ppo_config": ppo.to_dict(), "seed": seed})
        if step > 0:  # brax reports the first evaluation before it hands over the params
            t = training_meta(step, False)
            save_state(out / TRAIN_STATE, latest["params"], {**progress, **{k: t[k] for k in ("env_steps", "wall_s", "cpu_s", "segments")}})
        log(f"[expert train] {row['steps']:>12,} / {ppo.num_timesteps:,} steps  {elapsed:7.1f} s  "
            f"{row['train_sps']:>9,.0f} steps/s  eval reward {row['eval_reward']:.3f} ± {row['eval_reward_std']:.3f}  "
            f"episode length {row['eval_episode_length']:.0f}")
        # Stop when another evaluation interval (as long as the last one) would overrun the budget.
        if ppo.max_minutes is not None and step > 0 and done + step < ppo.num_timesteps and elapsed + interval > 60.0 * ppo.max_minutes:
            raise _Budget

    epoch = _epoch_steps(ppo)
    epochs = int(np.ceil((ppo.num_timesteps - done) / epoch))
    if epochs <= 0:
        raise UserInputError(f"--resume: the run in {out} is complete ({done:,} of {ppo.num_timesteps:,} steps); raise --timesteps to go on")
    log(f"[expert train] {ppo.num_timesteps - done:,} steps to go ({done:,} done), {ppo.num_envs} envs, seed {seed}, "
        f"on {jax.default_backend()}{', from ' + str(init_from) if init_from else ''}; compiling (minutes on CPU) ...")
    stopped_early = False
    try:
        ppo_train.train(
            environment=env, num_timesteps=epochs * epoch, num_envs=ppo.num_envs, episode_length=ppo.episode_length,
            wrap_env_fn=wrap_for_training, batch_size=ppo.batch_size, num_minibatches=ppo.num_minibatches,
            unroll_length=ppo.unroll_length, num_updates_per_batch=ppo.num_updates_per_batch,
            discounting=ppo.discounting, learning_rate=ppo.learning_rate, entropy_cost=ppo.entropy_cost,
            max_grad_norm=ppo.max_grad_norm, clipping_epsilon=ppo.clipping_epsilon, gae_lambda=ppo.gae_lambda,
            normalize_observations=True, num_evals=epochs + 1, num_eval_envs=ppo.num_eval_envs,
            deterministic_eval=True, network_factory=factory, seed=seed + segment, restore_params=restore,
            progress_fn=on_progress, policy_params_fn=on_params)
    except _Budget:
        stopped_early = True
        log(f"[expert train] wall-clock budget of {ppo.max_minutes} min reached; keeping the policy at step {latest['step']:,}")
    meta = {**latest["meta"], "training": {**training_meta(latest["step"] - done, latest["step"] >= ppo.num_timesteps),
                                           "stopped_by_budget": stopped_early,
                                           "final_eval_reward": curve[-1]["eval_reward"] if curve else None}}
    save_policy(out / POLICY_FILE, _policy_weights(latest["params"], meta))
    if curve:
        _plot_curve(out / CURVE_PNG, curve)
    summary = {"policy": str(out / POLICY_FILE), "curve": str(out / CURVE_JSON), **meta["training"]}
    log(f"[expert train] wrote {out / POLICY_FILE} ({latest['step']:,} steps, {meta['training']['wall_s']:.0f} s)")
    return summary
