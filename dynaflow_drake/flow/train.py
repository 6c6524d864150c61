"""Algorithm 1: train D_θ through Φ (or a baseline) on H-windows, data-parallel over local devices.

X_t = (1 - t) X_0 + t X_1 in normalized state space, X_0 ~ N(0, I), t ~ U(0, 1);
loss = mean(W ⊙ (Ẑ1 - Z1)^2) with Ẑ1 = norm(Φ(x0, D_θ(X_t, c, t))) for DynaFlow.
The batch axis is sharded over a 1-D device mesh ("data"); parameters are replicated.
Every step key is fold_in(seed, step), so a resumed run continues exactly.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from tqdm import tqdm

from dynaflow_drake.data.conditioning import COND_SLICES
from dynaflow_drake.data.dataset import dataset_hash, load_dataset
from dynaflow_drake.data.split import split_by_trajectory
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.checkpoint import FLOW_KIND, MANIFEST, load_checkpoint, read_manifest, save_checkpoint
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.dit import count_params
from dynaflow_drake.flow.augment import augment, perturbation_scale
from dynaflow_drake.flow.model import FlowModel, network_input, tree_is_finite
from dynaflow_drake.flow.normalizer import Standardizer
from dynaflow_drake.flow.paths import interpolate
from dynaflow_drake.io import json_safe, png_bytes, write_bytes_atomic
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot.config import GO1, Go1Config

NORMALIZER_WINDOWS = 20_000
# Config keys that only the training loop reads: runs that differ in these alone share one compiled update.
LOOP_ONLY_KEYS = ("steps", "log_every", "checkpoint_every", "seed", "held_out_fraction")
_UPDATES: dict = {}  # the jitted update of each setup (tracing Φ's gradient costs ~20 s on a CPU, per Trainer)


class NonFiniteError(RuntimeError):
    """The loss or gradient became NaN/inf; the last checkpoint on disk is the last good one."""


def loss_fn(model: FlowModel, weights, params, batch, key):
    """The flow-matching x1-prediction loss of Algorithm 1 for one batch; `weights` the loss mask, (H, D) or one per
    window (B, H, D)."""
    method = model.method
    kt, kz = jax.random.split(key)
    B = batch["x0"].shape[0]
    z1 = method.target(model.state_norm.normalize(batch["X1"], jnp), batch.get("U"))
    t = jax.random.uniform(kt, (B,)) ** model.train_config.flow_time_power
    z_t = interpolate(jax.random.normal(kz, z1.shape), z1, t)
    z1_hat, _, _ = model.predict_x1(params, z_t, batch["cond"], t, batch["x0"])
    return jnp.mean(weights * (z1_hat - z1) ** 2)


def window_mask(weights, cond):
    """The loss mask of each window: `weights` (H, D) as it is, or per gait (G, H, D) the row of each window's gait
    one-hot in c (B, ...) -> (B, H, D)."""
    if weights.ndim == 2:
        return weights
    return weights[jnp.argmax(cond[:, COND_SLICES["gait"]], axis=1)]


def fit_normalizers(arrays: dict, config: TrainConfig) -> tuple[Standardizer, Standardizer]:
    """State and conditioning normalizers from up to NORMALIZER_WINDOWS random training windows (the
    conditioning one over the network's input: model.network_input of c)."""
    sample = jax.jit(batches.sample_windows, static_argnums=(2, 3))(arrays, jax.random.PRNGKey(config.seed), NORMALIZER_WINDOWS,
                                                                    config.horizon)
    states = np.concatenate([np.asarray(sample["X1"]).reshape(-1, 37), np.asarray(sample["x0"])])
    return Standardizer.fit(states, floor=config.state_std_floor), Standardizer.fit(network_input(np.asarray(sample["cond"]), config, np))


@dataclasses.dataclass
class Trainer:
    """Holds the compiled step, the device arrays and the training state of one run."""

    model: FlowModel
    config: TrainConfig
    arrays: dict
    state: dict
    mesh: Mesh
    init_from: dict | None = None  # the checkpoint a warm-started run began from (recorded in the manifest)
    throughput: dict | None = None  # this run's compile time and steady step time, windows/s, peak memory
    mix_hash: str | None = None  # the --mix dataset's hash (recorded in the manifest)

    @classmethod
    def create(cls, config: TrainConfig, arrays: dict, robot: Go1Config = GO1, normalizers=None, devices=None) -> "Trainer":
        """Fit normalizers (unless given), initialize parameters and optimizer on `devices` (default: all)."""
        state_norm, cond_norm = normalizers or fit_normalizers(arrays, config)
        model = FlowModel(config, robot, state_norm, cond_norm, network_dtype=config.network_dtype)
        mesh = Mesh(np.array(devices or jax.devices()), ("data",))
        if config.batch_size % mesh.size:
            raise UserInputError(f"batch_size {config.batch_size} is not divisible by the {mesh.size} devices")
        params = model.init_params(jax.random.PRNGKey(config.seed))
        state = {"params": params, "ema_params": params, "opt_state": _optimizer(config).init(params),
                 "step": jnp.zeros((), jnp.int32), "nonfinite": jnp.zeros((), jnp.int32)}
        replicated = NamedSharding(mesh, P())
        return cls(model, config, _put(arrays, replicated), _put(state, replicated), mesh)

    def restore(self, train_state: bytes) -> None:
        """Load a training state saved by `save` (msgpack; never unpickles)."""
        restored = flax.serialization.from_bytes(jax.device_get(self.state), train_state)
        self.state = _put(restored, NamedSharding(self.mesh, P()))

    def warm_start(self, source) -> None:
        """Start from a checkpoint's EMA weights and step count, with a fresh optimizer (`dynaflow train --init-from`)."""
        meta, ours = source.meta, self.config.to_dict()
        for key in ("method", "model", "horizon"):
            if meta["train_config"].get(key) != ours[key]:
                raise UserInputError(f"{source.path}: --init-from a checkpoint with another {key} "
                                     f"({meta['train_config'].get(key)!r}, this run: {ours[key]!r})")
        params = jax.tree_util.tree_map(jnp.asarray, source.ema_params)
        if jax.tree_util.tree_structure(params) != jax.tree_util.tree_structure(self.state["params"]):
            raise UserInputError(f"{source.path}: --init-from weights do not match this run's network")
        state = {"params": params, "ema_params": params, "opt_state": _optimizer(self.config).init(params),
                 "step": jnp.asarray(meta["step"], jnp.int32), "nonfinite": jnp.zeros((), jnp.int32)}
        self.state = _put(state, NamedSharding(self.mesh, P()))
        self.init_from = {"path": str(source.path), "step": int(meta["step"]), "dataset_hash": meta.get("dataset_hash"),
                          "weights_sha256": meta["files"], "optimizer": "fresh Adam state"}

    @property
    def step(self) -> int:
        return int(self.state["step"])

    def compiled_step(self):
        """The jitted update: sample a batch on device, shard it over the mesh, Adam + EMA. Trainers of the same
        setup (network, loss, optimizer, normalizers, robot, devices) get the same function, so JAX traces it once."""
        key = json.dumps([{k: v for k, v in self.config.to_dict().items() if k not in LOOP_ONLY_KEYS},
                          self.model.robot.to_dict(), self.model.state_norm.to_dict(), self.model.cond_norm.to_dict(),
                          [d.id for d in self.mesh.devices.flat]], sort_keys=True, default=str)
        if key not in _UPDATES:
            if len(_UPDATES) >= 4:  # a few setups per process at most (tests, benches); drop the oldest
                _UPDATES.pop(next(iter(_UPDATES)))
            _UPDATES[key] = self._build_update()
        return _UPDATES[key]

    def _build_update(self):
        model, config, mesh = self.model, self.config, self.mesh
        # the loss mask, or with gait_state_weights one per gait, picked per window before gait dropout hides the gait
        weights = jnp.asarray(config.gait_weights() if config.gait_state_weights else config.weights())
        optimizer = _optimizer(config)
        data = NamedSharding(mesh, P("data"))
        scale = perturbation_scale(config.initial_state_noise)

        def update(state, arrays, key):
            kb, kl = jax.random.split(key)
            batch = batches.sample_windows(arrays, kb, config.batch_size, config.horizon, config.mix_windows)
            mask = window_mask(weights, batch["cond"])
            batch = augment(batch, jax.random.fold_in(kb, 1), scale, config.gait_dropout)
            batch = jax.lax.with_sharding_constraint(batch, data)
            loss, grads = jax.value_and_grad(lambda p: loss_fn(model, mask, p, batch, kl))(state["params"])
            grad_norm = optax.global_norm(grads)
            updates, opt_state = optimizer.update(grads, state["opt_state"], state["params"])
            params = optax.apply_updates(state["params"], updates)
            ema = jax.tree_util.tree_map(lambda e, p: config.ema_decay * e + (1 - config.ema_decay) * p, state["ema_params"], params)
            finite = jnp.isfinite(loss) & jnp.isfinite(grad_norm) & tree_is_finite(params)
            new = {"params": params, "ema_params": ema, "opt_state": opt_state, "step": state["step"] + 1,
                   "nonfinite": state["nonfinite"]}
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, state)
            new["step"] = state["step"] + 1
            new["nonfinite"] = state["nonfinite"] + (~finite).astype(jnp.int32)
            return new, {"loss": loss, "grad_norm": grad_norm}

        return jax.jit(update, donate_argnums=0)

    def manifest(self, dataset_hash: str) -> dict:
        return {
            "kind": FLOW_KIND,
            "train_config": self.config.to_dict(),
            "conventions": self.model.robot.to_dict(),
            "model_hash": model_hash(self.model.robot),
            "state_normalizer": self.model.state_norm.to_dict(),
            "cond_normalizer": self.model.cond_norm.to_dict(),
            "dataset_hash": dataset_hash,
            **({"mix_dataset_hash": self.mix_hash} if self.mix_hash else {}),
            "step": self.step,
            "param_count": count_params(self.state["params"]),
            **({"init_from": self.init_from} if self.init_from else {}),
            **({"throughput": {**self.throughput, "devices": [d.device_kind for d in self.mesh.devices.flat]}}
               if self.throughput else {}),
        }

    def save(self, out: Path, dataset_hash: str) -> None:
        save_checkpoint(out, self.manifest(dataset_hash), self.state["ema_params"], train_state=self.state)


def _optimizer(config: TrainConfig):
    lr = config.learning_rate
    if config.warmup_steps:
        lr = optax.join_schedules([optax.linear_schedule(0.0, lr, config.warmup_steps), optax.constant_schedule(lr)],
                                  [config.warmup_steps])
    return optax.chain(optax.clip_by_global_norm(config.grad_clip), optax.adam(lr))


def _put(tree, sharding):
    """Place a host pytree on all devices of the sharding (multi-host safe: every process holds the data)."""
    return jax.tree_util.tree_map(lambda x: jax.make_array_from_process_local_data(sharding, np.asarray(x)), tree)


def _load_training_data(dataset_path: Path, config: TrainConfig):
    ds = load_dataset(dataset_path, config.robot())
    if config.method == "sa" and ds.actions is None:
        raise UserInputError(f"{dataset_path}: method 'sa' needs actions, the dataset is state-only")
    train_idx, held_idx = split_by_trajectory(ds, config.held_out_fraction, config.seed)
    return ds, train_idx, held_idx, dataset_hash(ds)


def train(dataset_path: Path, config: TrainConfig, out: Path, resume: bool = False, progress: bool = True,
          max_seconds: float | None = None, init_from: Path | None = None, mix: Path | None = None) -> dict:
    """Run (or resume) a training run into `out`; returns the final metrics.

    `init_from`: start a new run from that checkpoint's EMA weights, normalizers and step count (a fresh
    optimizer), e.g. to continue a shipped weights-only checkpoint. `mix`: a second dataset (all of its
    trajectories) that supplies config.mix_fraction of every batch; the normalizers come from `dataset_path`.
    """
    out = Path(out)
    if (out / MANIFEST).exists() and not resume:
        raise UserInputError(f"{out}: already holds a checkpoint; pass --resume to continue it or choose another --out")
    if init_from is not None and resume:
        raise UserInputError("--init-from starts a new run; --resume continues the one in --out: pass one of them")
    source = load_checkpoint(init_from) if init_from is not None else None
    ds, train_idx, _, data_hash = _load_training_data(dataset_path, config)
    arrays = batches.device_arrays(ds, train_idx, config.horizon, config.constant_command_windows)
    mix_hash = None
    if (mix is None) != (config.mix_windows == 0):
        raise UserInputError(f"--mix and mix_fraction go together: got --mix {mix} with mix_fraction {config.mix_fraction} "
                             f"({config.mix_windows} windows a batch)")
    if mix is not None:
        mix_ds, mix_idx, _, mix_hash = _load_training_data(mix, dataclasses.replace(config, held_out_fraction=0.0))
        arrays["mix"] = batches.device_arrays(mix_ds, mix_idx, config.horizon, config.constant_command_windows)
        if ("actions" in arrays) != ("actions" in arrays["mix"]):  # only sa reads them, and then both have them
            arrays.pop("actions", None)
            arrays["mix"].pop("actions", None)
    resuming = resume and (out / MANIFEST).exists()
    meta = read_manifest(out) if resuming else source.meta if source is not None else None
    if resuming:
        recorded = TrainConfig.from_dict(meta["train_config"], source=str(out)).to_dict()  # keys added since: defaults
        if _without_steps(json.loads(json.dumps(recorded))) != _without_steps(json.loads(json.dumps(config.to_dict()))):
            raise UserInputError(f"{out}: --resume with a different config than the checkpoint's (only `steps` may change)")
        if meta["dataset_hash"] != data_hash or meta.get("mix_dataset_hash") != mix_hash:
            raise UserInputError(f"{out}: --resume with a different dataset or --mix than the checkpoint's (hashes "
                                 f"{data_hash[:12]}, {(mix_hash or '-')[:12]} vs {meta['dataset_hash'][:12]}, "
                                 f"{(meta.get('mix_dataset_hash') or '-')[:12]})")
    normalizers = None if meta is None else (Standardizer.from_dict(meta["state_normalizer"]), Standardizer.from_dict(meta["cond_normalizer"]))
    trainer = Trainer.create(config, arrays, robot=config.robot(), normalizers=normalizers)
    trainer.mix_hash = mix_hash
    if source is not None:
        trainer.warm_start(source)
        carry_metrics(source.path, out, trainer.step)
    elif resuming:
        trainer.restore(load_checkpoint(out, with_train_state=True).train_state)
        trainer.init_from = meta.get("init_from")
    return run_loop(trainer, out, data_hash, progress, max_seconds)


def _without_steps(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != "steps"}


def run_loop(trainer: Trainer, out: Path, data_hash: str, progress: bool = True, max_seconds: float | None = None) -> dict:
    """Step until config.steps (or max_seconds of wall time), logging metrics.jsonl and checkpointing; stops on NaN/inf."""
    config = trainer.config
    update = trainer.compiled_step()
    base_key = jax.random.PRNGKey(config.seed + 1)
    metrics_path = out / "metrics.jsonl"
    history = _read_metrics(metrics_path, up_to=trainer.step)
    pending, t_start, last = [], time.perf_counter(), {}
    start = trainer.step
    bar = tqdm(total=config.steps, initial=start, disable=not progress, desc=f"train {config.method}", unit="step")
    t_steady = None  # wall time when the first (compiling) step of this run finished
    for step in range(start, config.steps):
        trainer.state, m = update(trainer.state, trainer.arrays, jax.random.fold_in(base_key, step))
        pending.append(m)
        bar.update(1)
        done = step + 1
        if t_steady is None:
            jax.block_until_ready(m)
            t_steady = time.perf_counter()
            trainer.throughput = {"compile_s": t_steady - t_start, "batch_size": config.batch_size}
        if done % config.log_every == 0 or done == config.steps:
            if int(trainer.state["nonfinite"]) > 0:
                bar.close()
                raise NonFiniteError(f"non-finite loss or gradient before step {done}; the last good checkpoint is in {out}")
            ms = jax.device_get(pending)
            elapsed = time.perf_counter() - t_start
            last = {"step": done, "loss": float(np.mean([x["loss"] for x in ms])),
                    "grad_norm": float(np.mean([x["grad_norm"] for x in ms])),
                    "steps_per_s": (done - start) / elapsed, "elapsed_s": elapsed,
                    "windows": done * config.batch_size, "windows_per_s": (done - start) * config.batch_size / elapsed}
            if done - start > 1:
                steady = (done - start - 1) / (time.perf_counter() - t_steady)
                trainer.throughput.update(steady_step_ms=1e3 / steady, steady_windows_per_s=steady * config.batch_size,
                                          peak_device_bytes=peak_device_bytes())
                last["steady_windows_per_s"] = trainer.throughput["steady_windows_per_s"]
            history.append(last)
            pending = []
            bar.set_postfix(loss=f"{last['loss']:.4f}")
        out_of_time = max_seconds is not None and done % config.log_every == 0 and time.perf_counter() - t_start > max_seconds
        if done % config.checkpoint_every == 0 or done == config.steps or out_of_time:
            _write_metrics(metrics_path, history)  # first: rows past a checkpoint that a kill kept out are ignored
            trainer.save(out, data_hash)
            plot_loss(history, out / "loss.png")
        if out_of_time:
            break
    bar.close()
    return last


def peak_device_bytes() -> int | None:
    """Peak memory in use on the first local device (None where the backend keeps no statistics, e.g. CPU)."""
    stats = jax.local_devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def _read_metrics(path: Path, up_to: int) -> list[dict]:
    if not path.exists():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if r["step"] <= up_to]


def carry_metrics(source: Path, out: Path, up_to: int) -> None:
    """Start `out`'s metrics.jsonl with the source run's rows up to its step, so the loss curve is continuous."""
    rows = _read_metrics(source / "metrics.jsonl", up_to)
    if rows:
        out.mkdir(parents=True, exist_ok=True)
        _write_metrics(out / "metrics.jsonl", rows)


def _write_metrics(path: Path, rows: list[dict]) -> None:
    write_bytes_atomic(path, "".join(json.dumps(json_safe(r), allow_nan=False) + "\n" for r in rows).encode())


def plot_loss(rows: list[dict], path: Path) -> None:
    """Loss curve PNG (log scale)."""
    if not rows:
        return
    import matplotlib  # matplotlib: only when the curve is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: only when the curve is drawn

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r["step"] for r in rows], [r["loss"] for r in rows])
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    write_bytes_atomic(path, png_bytes(fig))
