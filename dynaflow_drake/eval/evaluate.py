"""`evaluate`: the SAE/TRE benchmark of methods on the same held-out windows and noise (the library of `dynaflow evaluate`
and `dynaflow table`).

Every method (dynaflow_drake.eval.methods: a checkpoint's own method via `--checkpoint`, or any kind,
baselines included, via `--method`) plans from the same n held-out (x0, c) of the dataset (or of all
its trajectories, `--windows all`) with the same fixed initial Gaussian sample; SAE is computed over
all H transitions of every plan (x0 -> first state included), TRE per plan against the reference
window; K plans per entry are also tracked in simulation. Writes results.json (statistics and the
protocol), metrics.npz (the values), sae_tre.png and tracking.png; `dynaflow table` also table.md.
"""

from __future__ import annotations

import inspect
import time
from pathlib import Path

import numpy as np

from dynaflow_drake.data.dataset import dataset_hash, load_dataset
from dynaflow_drake.data.split import split_by_trajectory
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval.methods import PHI_RULE, Context, MethodSpec, Sampler
from dynaflow_drake.eval.tre import speed_bias, tre, tre_by_group
from dynaflow_drake.machine import machine_info

DATA_LABEL = "Data"
CHECKPOINT_RULE = ("the EMA weights of the checkpoint each directory holds (its checkpoint.json 'step'; the trainer "
                   "keeps only its latest save, so this is the final checkpoint of the run, not one chosen by a score)")
SPLIT_KEYS = ("held_out_fraction", "seed", "horizon")
WINDOW_RULES = {"held-out": "n windows drawn uniformly (with replacement) from the held-out trajectories of the checkpoints' split",
                "all": "n windows drawn uniformly (with replacement) from every trajectory of the dataset"}
WINDOW_SOURCES = tuple(WINDOW_RULES)


def _checkpoint_info(methods: dict[str, MethodSpec]) -> dict[str, dict]:
    """Per checkpoint (by its report name): path, method, step, hashes, split, training config."""
    from dynaflow_drake.flow.checkpoint import read_manifest  # flax: only for this command

    info = {}
    for spec in methods.values():
        name, path = spec.source, spec.checkpoint
        if name in info:
            if Path(info[name]["path"]) != Path(path):
                raise UserInputError(f"checkpoint name {name!r} stands for two paths ({info[name]['path']}, {path})")
            continue
        meta = read_manifest(path)
        if meta.get("kind", "dynaflow_flow_model") != "dynaflow_flow_model":
            raise UserInputError(f"{path}: a {meta['kind']} checkpoint, not a flow model (pass an inverse-dynamics one as --id-model)")
        tc = meta["train_config"]
        info[name] = {"path": str(path), "method": tc["method"], "step": meta["step"], "train_steps": tc["steps"],
                      "complete": meta["step"] >= tc["steps"], "param_count": meta.get("param_count"),
                      "dataset_hash": meta.get("dataset_hash"), "model_hash": meta["model_hash"],
                      "saved_at": meta.get("saved_at"), "split": {k: tc.get(k) for k in SPLIT_KEYS}, "train_config": tc}
    return info


def _check_consistent(info: dict[str, dict], data_hash: str, allow_dataset_mismatch: bool, windows_from: str = "held-out") -> None:
    """All checkpoints must share the robot model and the held-out split (with --windows all: the horizon), and
    (unless allowed) the dataset."""
    names = list(info)
    first = info[names[0]]
    shared = (lambda i: i["split"]) if windows_from == "held-out" else (lambda i: {"horizon": i["split"]["horizon"]})
    for name in names[1:]:
        for key, value in (("model_hash", lambda i: i["model_hash"]), ("split", shared)):
            if value(info[name]) != value(first):
                raise UserInputError(f"--checkpoint {name}: {key} {value(info[name])} differs from {names[0]}'s {value(first)}; "
                                     "methods must share the robot model and the held-out split to be compared")
    for name, i in info.items():
        if i["dataset_hash"] != data_hash and not allow_dataset_mismatch:
            raise UserInputError(f"--checkpoint {name}: trained on dataset {str(i['dataset_hash'])[:12]}…, --dataset has hash "
                                 f"{data_hash[:12]}… (pass --allow-dataset-mismatch to evaluate anyway)")


def _draw_windows(dataset: Path, ds, train_config, n: int, seed: int, source: str) -> dict:
    """n windows (numpy) drawn uniformly with seed `seed` from the held-out trajectories of the checkpoints' split, or from all."""
    import jax  # JAX: only for this command

    from dynaflow_drake.flow import batches  # JAX: only for this command
    from dynaflow_drake.flow.evaluation import held_out_windows  # JAX: only for this command

    if source not in WINDOW_SOURCES:
        raise UserInputError(f"--windows: expected one of {list(WINDOW_SOURCES)}, got {source!r}")
    if source == "held-out":
        _, held = split_by_trajectory(ds, train_config.held_out_fraction, train_config.seed)
        if held.size == 0:
            raise UserInputError(f"{dataset}: the checkpoints' split (held_out_fraction {train_config.held_out_fraction}) holds out "
                                 f"no trajectory of the {ds.n_trajectories}; pass --windows all to evaluate on all of them")
        return held_out_windows(dataset, train_config, n, seed)
    arrays = batches.device_arrays(ds, np.arange(ds.n_trajectories), train_config.horizon)
    return {k: np.asarray(v) for k, v in batches.sample_windows(arrays, jax.random.PRNGKey(seed), n, train_config.horizon).items()}


def _sample_entries(methods: dict[str, MethodSpec], windows: dict, n: int, noise_seed: int, flow_steps: int,
                    id_model: Path | None, progress: bool):
    """label -> {"states", "actions" (None where the method has none), "checkpoint", "variant", "method"}; also the robot config."""
    from tqdm import tqdm  # tqdm: not at CLI startup

    ctx, entries, timings, cfg = Context(n, flow_steps, id_model), {}, {}, None
    for label, spec in tqdm(methods.items(), desc="sampling", unit="method", disable=not progress):
        t = time.perf_counter()
        sampler = Sampler(label, spec, ctx)
        cfg = sampler.cfg
        states, actions = sampler.sample(windows["x0"], windows["cond"], noise_seed)
        entries[label] = {"states": states, "actions": actions, "checkpoint": spec.source, "variant": sampler.variant(),
                          "method": sampler.describe()}
        timings[label] = time.perf_counter() - t
    return entries, cfg, timings


def evaluate(dataset: Path, methods: dict[str, MethodSpec], out: Path, n: int = 256, seed: int = 0, windows_from: str = "held-out",
             noise_seed: int | None = None, flow_steps: int = 1, solver: dict | None = None, sae_batch: int = 4096,
             tracking: int = 4, allow_dataset_mismatch: bool = False, log_y: bool = False, progress: bool = True,
             id_model: Path | None = None) -> dict:
    """Run the benchmark of `methods` (label -> MethodSpec) and write the report into `out`; returns the results dict (also results.json)."""
    from tqdm import tqdm  # tqdm: not at CLI startup

    from dynaflow_drake.eval import report, sae as sae_mod, tracking as trk  # JAX: only for this command
    from dynaflow_drake.flow.config import TrainConfig  # flax: only for this command

    noise_seed = seed if noise_seed is None else noise_seed
    for key, value, low in (("--n", n, 1), ("--flow-steps", flow_steps, 1), ("--sae-batch", sae_batch, 1), ("--tracking", tracking, 0)):
        if value < low:
            raise UserInputError(f"{key}: expected >= {low}, got {value}")
    if tracking > n:
        raise UserInputError(f"--tracking: expected at most --n ({n}) plans, got {tracking}")
    if not methods:
        raise UserInputError("expected at least one method (--checkpoint NAME=PATH or --method NAME=KIND:CHECKPOINT)")
    settings = sae_mod.solver_settings(**(solver or {}))
    accepted = inspect.signature(sae_mod.solve_inverse_dynamics).parameters
    solver_kwargs = {k: v for k, v in settings.items() if k in accepted and k != "batch"}  # the recorded settings are the ones used
    timings, t0 = {}, time.perf_counter()

    info = _checkpoint_info(methods)
    ds = load_dataset(dataset)
    data_hash = dataset_hash(ds)
    _check_consistent(info, data_hash, allow_dataset_mismatch, windows_from)
    train_config = TrainConfig.from_dict(next(iter(info.values()))["train_config"])
    windows = _draw_windows(dataset, ds, train_config, n, seed, windows_from)
    del ds
    entries, cfg, timings["sampling_per_method"] = _sample_entries(methods, windows, n, noise_seed, flow_steps, id_model, progress)
    entries = {DATA_LABEL: {"states": windows["X1"], "actions": windows.get("U"), "checkpoint": None, "variant": "reference windows",
                            "method": None}, **entries}
    timings["sampling"] = time.perf_counter() - t0

    t = time.perf_counter()
    blocks, arrays, plot_samples = {}, {}, {}
    for label, e in tqdm(entries.items(), desc="SAE", unit="entry", disable=not progress):
        sae_values, groups = report.admissibility(cfg, windows["x0"], e["states"], batch=min(sae_batch, n * cfg.horizon), **solver_kwargs)
        is_data = label == DATA_LABEL
        tre_values = None if is_data else tre(windows["X1"], e["states"])
        compared = {} if is_data else {"tre_groups": tre_by_group(windows["X1"], e["states"]),
                                       "speed_bias": speed_bias(windows["X1"], e["states"])}
        blocks[label] = {"checkpoint": e["checkpoint"], "variant": e["variant"], "method": e["method"],
                         **report.entry_metrics(sae_values, groups, tre_values, **compared)}
        arrays[f"{label}/sae"] = sae_values
        arrays[f"{label}/states"] = np.asarray(e["states"], np.float32)
        if e["actions"] is not None:
            arrays[f"{label}/actions"] = np.asarray(e["actions"], np.float32)
        if tre_values is not None:
            arrays[f"{label}/tre"] = tre_values
        plot_samples[label] = {"sae": sae_values, "tre": tre_values}
    timings["sae_tre"] = time.perf_counter() - t

    out = Path(out)
    files = {"arrays": report.ARRAYS, "box_plot": report.BOX_PLOT}
    if tracking:
        t = time.perf_counter()
        labels = list(entries)
        plans = np.concatenate([entries[label]["states"][:tracking] for label in labels])
        x0 = np.tile(windows["x0"][:tracking], (len(labels), 1))
        result = trk.track(cfg, x0, plans, progress=progress, **solver_kwargs)
        tracked = {label: {k: v[j * tracking:(j + 1) * tracking] for k, v in result.items()} for j, label in enumerate(labels)}
        for label in labels:
            blocks[label]["tracking"] = trk.survival_summary(tracked[label])
            arrays[f"{label}/tracked_states"] = tracked[label]["states"]
        trk.tracking_plot(cfg, {label: windows["x0"][:tracking] for label in labels}, tracked, out / trk.TRACKING)
        files["tracking_plot"] = trk.TRACKING
        timings["tracking"] = time.perf_counter() - t

    arrays["x0"], arrays["reference"] = windows["x0"], windows["X1"]
    report.save_arrays(out / report.ARRAYS, arrays)
    report.box_plot(plot_samples, out / report.BOX_PLOT, log_y=log_y)
    timings["total"] = time.perf_counter() - t0
    results = {
        "kind": "dynaflow_evaluation",
        "protocol": {
            "dataset": str(dataset), "dataset_hash": data_hash, "n_samples": n, "window_seed": seed, "noise_seed": noise_seed,
            "flow_steps": flow_steps, "horizon": cfg.horizon, "split": next(iter(info.values()))["split"],
            "phi_for_rollout_entries": PHI_RULE,
            "windows": windows_from, "windows_rule": WINDOW_RULES[windows_from],
            "checkpoint_selection": CHECKPOINT_RULE,
            "checkpoints": info,
            "id_model": None if id_model is None else str(id_model),
            "allow_dataset_mismatch": allow_dataset_mismatch,
            "sae": {"transitions": "all H per plan: x0 -> X[0], X[i] -> X[i+1]", "headline_norm": "L2 over the raw 37-d state",
                    "by_group": "L2 norm of the same residual restricted to each group of dynaflow_drake.robot.state.GROUPS",
                    "solver": {**settings, "box": [-1.0, 1.0], "batch": min(sae_batch, n * cfg.horizon)}},
            "tre": "per plan: mean over H x 37 of the squared raw-state difference to the reference window (same x0, same fixed noise)",
            "speed_bias": "per plan: |mean base-frame v_x over its H states| minus the reference window's (m/s); < 0: slower",
            "tracking": None if not tracking else {
                "plans_per_entry": tracking, "windows": f"the first {tracking} of the n",
                "rule": "u_i = ID(simulated state, plan state i), simulated with Φ's one-step f, chained from the simulated state",
                "failure": {"min_height": cfg.fail_height_tracking, "min_up_z": cfg.fail_min_up_z}},
            "files": files, "timings_s": timings, "machine": machine_info(),
            "created_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
        "entries": blocks,
    }
    report.write_results(out / report.RESULTS, results)
    return results
