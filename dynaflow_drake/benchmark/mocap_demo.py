"""`dynaflow mocap demo CLIP --out DIR`: the DynaFlow paper's gallop from the public dog clip in one command.

Retarget the marker file (frames [0, end)) to DIR/gallop.npz, train DynaFlow on it into DIR/dynaflow (resumable),
then from the clip's first state run scenarios/gallop_mocap.yaml twice: the open-loop chain of one action per clip
frame (DIR/chain) and the closed loop (DIR/closed_loop); last, the clip against both (DIR/compare.json and the
before/after figure DIR/before_after.png). Each step's outputs are written atomically; a finished step is reused
by the next call with the same DIR, so a run stopped by --max-minutes continues with the same command.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from dynaflow_drake.composition.commands import run_scenario
from dynaflow_drake.data.dataset import load_dataset, save_dataset
from dynaflow_drake.data.mocap_compare import compare, plot_comparison
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_json_atomic
from dynaflow_drake.robot.config import GO1, REPO_ROOT

SCENARIO = REPO_ROOT / "scenarios" / "gallop_mocap.yaml"
CLIP_END = 154  # marker frames [0, 154) of dog_run01: 128 Go1 states at 50 Hz, the paper's 2.54 s


def run_states(run_dir: Path) -> np.ndarray:
    """The executed true states (N + 1, 37) of a `dynaflow run` output folder: every tick's, then the final one."""
    with np.load(run_dir / "log.npz") as log:
        return np.vstack([log["true_state"], log["final_true_state"][None]])


def chain(dataset: Path, checkpoint: Path, out: Path, num_actions: int, progress: bool = True) -> dict:
    """The open-loop chain of `num_actions` actions from the clip's first state (scenarios/gallop_mocap.yaml with its
    controller replaced), run to the end whatever happens; returns the run's summary."""
    duration = num_actions * GO1.control_dt
    text = (f"{{duration: {duration}, stop_on_failure: false, "
            f"controller: !OpenLoopChain {{planner: {{checkpoint: '{checkpoint}'}}, num_actions: {num_actions}}}}}")
    return run_scenario(SCENARIO, out, [f"robot.initial_state.dataset={dataset}"], scenario_text=text, progress=progress)


def closed_loop(dataset: Path, checkpoint: Path, out: Path, seconds: float, progress: bool = True) -> dict:
    """scenarios/gallop_mocap.yaml (receding horizon from the clip's first state) for `seconds`, stopped at a fall."""
    overrides = [f"robot.initial_state.dataset={dataset}", f"controller.planner.checkpoint={checkpoint}", f"duration={seconds}"]
    return run_scenario(SCENARIO, out, overrides, progress=progress)


def before_after(dataset: Path, runs: dict[str, Path], out: Path) -> dict:
    """The clip against each run (label -> run folder): {label: summary} into out/compare.json, out/before_after.png."""
    trajectories = {"clip": load_dataset(dataset).states[0], **{label: run_states(d) for label, d in runs.items()}}
    summaries, ser = compare(GO1, trajectories)
    plot_comparison(ser, out / "before_after.png", "retargeted clip (before) and DynaFlow's executed rollouts (after)")
    write_json_atomic(out / "compare.json", summaries)
    return summaries


def check_demo(markers: Path, out: Path, config: str, steps: int | None, end: int, seconds: float, checkpoint: Path | None) -> None:
    """UserInputError (one line) for inputs the demo would fail on later: before anything is written."""
    from dynaflow_drake.composition.scenario import load_scenario, robot_config  # pydrake: only for this command
    from dynaflow_drake.flow.checkpoint import read_manifest  # flax: only for this command
    from dynaflow_drake.flow.config import TrainConfig  # flax: only for this command

    if not (out / "gallop.npz").exists() and not markers.is_file():
        raise UserInputError(f"{markers}: marker file not found (the dog clips of motion_imitation, retarget_motion/data; docs/mocap.md)")
    if steps is not None and steps < 1:
        raise UserInputError(f"--steps: expected >= 1, got {steps}")
    if end < 2:
        raise UserInputError(f"--end: expected a marker frame >= 2, got {end}")
    if not (np.isfinite(seconds) and seconds > 0):
        raise UserInputError(f"--seconds: expected a positive duration, got {seconds}")
    scale = robot_config(load_scenario(SCENARIO)).action_scale
    if checkpoint is not None:
        trained = tuple(read_manifest(checkpoint)["conventions"]["action_scale"])
        where = f"--checkpoint {checkpoint}"
    else:
        trained, where = TrainConfig.load(config).robot().action_scale, f"--config {config}"
    if tuple(trained) != tuple(scale):
        raise UserInputError(f"{where}: action scale {list(trained)}, but {SCENARIO.name}'s robot has {list(scale)}")


def retarget_clip(markers: Path, out: Path, end: int, progress: bool = True) -> Path:
    """DIR/gallop.npz from the marker file (kept if already there); DIR is made once the clip is."""
    from dynaflow_drake.data.retarget import retarget_file  # pydrake: only when the clip is made

    path = out / "gallop.npz"
    if not path.exists():
        ds, _ = retarget_file(markers, GO1, end=end, progress=progress)
        out.mkdir(parents=True, exist_ok=True)
        save_dataset(path, ds)
    return path


def train_model(dataset: Path, out: Path, config: str, steps: int | None, max_minutes: float | None, progress: bool = True) -> bool:
    """DIR/dynaflow trained to the config's steps (resumed where a run stopped); False if --max-minutes ran out first."""
    from dynaflow_drake.flow.checkpoint import MANIFEST, read_manifest  # flax: only for training
    from dynaflow_drake.flow.config import TrainConfig  # flax: only for training
    from dynaflow_drake.flow.train import train  # JAX: only for training

    cfg = TrainConfig.load(config)
    cfg = dataclasses.replace(cfg, steps=steps) if steps is not None else cfg
    path = out / "dynaflow"
    if (path / MANIFEST).exists() and read_manifest(path)["step"] >= cfg.steps:
        return True
    train(dataset, cfg, path, resume=True, progress=progress, max_seconds=None if max_minutes is None else 60 * max_minutes)
    return read_manifest(path)["step"] >= cfg.steps


def demo(markers: Path, out: Path, config: str = "gallop", steps: int | None = None, end: int = CLIP_END,
         seconds: float = 10.0, max_minutes: float | None = None, checkpoint: Path | None = None, progress: bool = True) -> dict:
    """The whole pipeline (module docstring); `checkpoint`: skip training and use that one. Returns the comparison
    with each stage's wall and CPU seconds under `timing`, or {} if training stopped at max_minutes."""
    timing = {}

    def timed(name, fn, *args, **kwargs):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn(*args, **kwargs)
        timing[name] = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
        return result

    dataset = timed("retarget", retarget_clip, markers, out, end, progress)
    if checkpoint is None:
        if not timed("train", train_model, dataset, out, config, steps, max_minutes, progress):
            return {}
        checkpoint = out / "dynaflow"
    n_actions = load_dataset(dataset).n_steps
    timed("chain", chain, dataset, checkpoint, out / "chain", n_actions, progress)
    timed("closed_loop", closed_loop, dataset, checkpoint, out / "closed_loop", seconds, progress)
    summaries = timed("compare", before_after, dataset, {"chain": out / "chain", "closed_loop": out / "closed_loop"}, out)
    write_json_atomic(out / "timing.json", timing)
    return {**summaries, "timing": timing}


def format_demo(result: dict, out: Path) -> str:
    """The before/after lines and the stages' times."""
    lines = ["| run | up (s) | max penetration (cm) | pitch peak to peak (deg) | strides in the clip's order | flight |",
             "|---|---|---|---|---|---|"]
    for label, s in result.items():
        if label != "timing":
            lines.append(f"| {label} | {s['up_s']:.2f} | {100 * s['penetration']['max_m']:.2f} | {s['pitch']['peak_to_peak_deg']:.1f} | "
                         f"{s['gait']['strides_in_order']:.2f} | {100 * s['contacts']['flight_fraction']:.0f} % |")
    lines.append("time: " + ", ".join(f"{k} {v['wall_s']:.0f} s wall / {v['cpu_s']:.0f} s CPU" for k, v in result["timing"].items()))
    lines.append(f"figure: {out / 'before_after.png'}; summaries: {out / 'compare.json'}")
    return "\n".join(lines)
