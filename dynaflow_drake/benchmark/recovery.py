"""Recovery data from the closed-loop benchmark: states a checkpoint's controller visits in the grid's receding-
horizon cells (tracking, switch, push), each continued by the expert (data.recovery) and saved as a dataset.

`dynaflow benchmark recovery-data` writes DIR/recovery.npz (a dataset: the continuations that stayed up) and
DIR/closed_loop_states.npz (every start state drawn, for `dynaflow data info --coverage`)."""

from __future__ import annotations

import datetime
import io
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dynaflow_drake.benchmark import grid as G
from dynaflow_drake.benchmark.run import load_checkpoints, tick_commands
from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.data.dataset import Dataset, make_meta, save_dataset
from dynaflow_drake.data.recovery import continue_with_expert
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_bytes_atomic
from dynaflow_drake.composition.batched import rollout_trials
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.failure import failure_limits


def visited_states(checkpoint: Path, grid: G.Grid, control: dict, per_trial: int, steps: int, seed: int,
                   min_time: float = 0.5, before_fall: float | None = None, progress: bool = True) -> dict:
    """Start states drawn from the closed-loop runs of the grid's receding-horizon cells: `per_trial` ticks per
    trial, uniform over [min_time, the last tick before a failure] (with `before_fall` s, a trial that failed draws
    from its last `before_fall` s before the failure instead, still not before min_time); with each, the action
    applied just before it and the command and gait of the `steps` ticks from it (the last one held past the run's
    end)."""
    ck = load_checkpoints({"planner": checkpoint})[0]
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("x0", "last_action", "commands", "gait", "cell")}
    cells = [c for c in G.cells(grid) if c.kind != "corridor"]
    for cell in tqdm(cells, desc="closed-loop cells", unit="cell", disable=not progress):
        trials = G.trial_scenarios(cell, grid, ck.path, ck.method, control)
        r = rollout_trials(trials, cell.name)
        dt = sc.robot_config(trials[0]).control_dt
        for b, trial in enumerate(trials):
            X, U = r.states[b], r.actions[b]
            ticks = draw_ticks(rng, S.failed(X, *_limits(trial)), per_trial, int(round(min_time / dt)),
                               None if before_fall is None else int(round(before_fall / dt)))
            if ticks is None:
                continue
            schedule = tick_commands(trial, len(X) + steps, dt)
            for k in ticks:
                out["x0"].append(X[k])
                out["last_action"].append(U[k - 1])
                out["commands"].append(schedule[k:k + steps, 1:])
                out["gait"].append(schedule[k:k + steps, 0])
                out["cell"].append(cell.name)
    if not out["x0"]:
        raise UserInputError(f"{checkpoint}: no closed-loop state after {min_time} s to start from (every trial fell earlier)")
    return {k: np.asarray(v) if k == "cell" else np.stack(v).astype(np.float32 if k != "gait" else np.int32)
            for k, v in out.items()}


def draw_ticks(rng, failed: np.ndarray, count: int, first: int, before_fall: int | None = None):
    """`count` ticks of a trial whose ticks `failed` (T,) bool, uniform over [first, the last tick before a failure];
    a trial that failed, with `before_fall` ticks, draws from its last `before_fall` ticks before the failure (still
    not before `first`). None where that range is empty."""
    last_ok = (int(np.argmax(failed)) if failed.any() else len(failed)) - 1
    if failed.any() and before_fall is not None:
        first = max(first, last_ok + 1 - before_fall)
    return None if last_ok < first else rng.integers(first, last_ok + 1, count)


def _limits(trial: sc.Scenario) -> tuple[float, float]:
    return failure_limits(sc.robot_config(trial), trial.failure)


def recovery_data(checkpoint: Path, expert, out: Path, grid: G.Grid, control: dict, per_trial: int = 8,
                  seconds: float = 2.0, seed: int = 0, before_fall: float | None = None, progress: bool = True) -> dict:
    """Write out/recovery.npz and out/closed_loop_states.npz (start states as visited_states draws them); return counts."""
    cfg = sc.robot_config(sc.Scenario())
    steps = int(round(seconds / cfg.control_dt))
    starts = visited_states(checkpoint, grid, control, per_trial, steps, seed, before_fall=before_fall, progress=progress)
    arrays = continue_with_expert(expert, cfg, starts["x0"], starts["last_action"], starts["commands"], starts["gait"])
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    meta = make_meta(cfg, seed=seed, source="dynaflow benchmark recovery-data", expert=getattr(expert, "name", "expert"),
                     precision="float32", created_at=now, checkpoint=str(checkpoint), grid=grid.name, controller=control,
                     per_trial=per_trial, before_fall=before_fall, recovered_phases=[float(p) for p in arrays["phase"]])
    out = Path(out)
    save_dataset(out / "recovery.npz", Dataset(arrays["states"], arrays["commands"], arrays["gait"], arrays["actions"], meta))
    buf = io.BytesIO()
    np.savez(buf, states=starts["x0"], cell=starts["cell"])
    write_bytes_atomic(out / "closed_loop_states.npz", buf.getvalue())
    return {"start_states": len(starts["x0"]), "kept": int(arrays["kept"].sum()),
            "dropped_falls": int((~arrays["kept"]).sum()), "steps": steps}
