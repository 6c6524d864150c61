"""Value-level fuzzing of every shipped scenario, Monte Carlo spec and training config (seeded).

Each case mutates one file 1 to 3 times: a type flipped, a non-finite or out-of-range number inserted, a key
dropped, duplicated or misspelled, a path pointed at a wrong file (a text file, a folder, a missing file, a
checkpoint of another kind, method or with corrupt weights, a pickled array), or --out pointed at a file; then
runs the command (`dynaflow run`, `montecarlo`, `train`) in-process as the CLI does. Its outcome must be exit 0
with complete outputs or exit 2 with one line and nothing written, never another exception; every file
written is scanned for NaN and infinity.

`stage="preflight"` stops each accepted case where its work would begin (the default suite); `stage="run"`
does the work, bounded for time: simulated time at most RUN_SECONDS (the scenario itself unchanged), Monte
Carlo trials in-process and --trials 1, planners loaded once per checkpoint; a training case builds its
trainer (normalizers, parameters) and stops before its first step, whose compile takes minutes on a CPU.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import random
import shutil
import time
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_data

from dynaflow_drake import cli
from dynaflow_drake.robot.config import REPO_ROOT

RUN_SECONDS = 0.3
SCENARIOS = sorted((REPO_ROOT / "scenarios").glob("*.yaml"))
SPECS = sorted((REPO_ROOT / "scenarios" / "montecarlo").glob("*.yaml"))
PRESETS = ("default", "small", "gallop", "default-fast", "command-fast", "command-small")
NON_FINITE = (float("nan"), float("inf"), float("-inf"))
OUT_OF_RANGE = (-1, 0, -0.5, 0.5, 1e9, -1e9, 1e300, 2**64, 1e-12, 70, 1.5e4)
OTHER_TYPES = ("text", "", True, None, [1, 2], {"a": 1}, 3.25, [])
PATH_KEYS = ("checkpoint", "model", "dataset", "dynaflow", "sa")


class Reached(Exception):
    """A case got past every check to where its work begins (preflight stage)."""


@dataclasses.dataclass
class Outcome:
    kind: str  # scenario | spec | train_config
    result: str  # refused | accepted | ran | traceback | partial
    detail: str = ""
    files: dict = dataclasses.field(default_factory=dict)  # file class -> count written
    nonfinite: dict = dataclasses.field(default_factory=dict)  # file class -> files with a NaN / inf


# --------------------------------------------------------------------------------------------- files


def base_files() -> dict[str, list[tuple[str, object]]]:
    """kind -> [(name, YAML data)] of the shipped files (training configs: every preset written out whole,
    and benchmarks/*.yaml)."""
    from dynaflow_drake.flow.config import TrainConfig

    configs = [(p, TrainConfig.load(p).to_dict()) for p in PRESETS]
    configs += [(p.name, yaml.safe_load(p.read_text())) for p in sorted((REPO_ROOT / "benchmarks").glob("*.yaml"))]
    return {"scenario": [(p.name, yaml_load_data(p.read_text(), private=True)) for p in SCENARIOS],
            "spec": [(p.name, yaml_load_data(p.read_text(), private=True)) for p in SPECS],
            "train_config": configs}


def wrong_files(root: Path) -> list[str]:
    """Paths that name the wrong thing for any path field."""
    root.mkdir(parents=True, exist_ok=True)
    ck = REPO_ROOT / "models" / "checkpoints"
    corrupt = root / "corrupt_checkpoint"
    if not corrupt.exists():
        shutil.copytree(ck / "dynaflow_go1", corrupt)
        weights = next(corrupt.glob("weights.msgpack.*"))
        data = bytearray(weights.read_bytes())
        data[len(data) // 3] ^= 0x55
        weights.write_bytes(bytes(data))
    np.savez(root / "pickled.npz", states=np.array([{"x": 1}], dtype=object))
    (root / "empty").write_bytes(b"")
    return [str(REPO_ROOT / "README.md"), str(REPO_ROOT / "models"), str(root / "absent"), str(ck / "id_go1"),
            str(ck / "vanilla_go1"), str(corrupt), str(root / "pickled.npz"), str(root / "empty"), "/dev/null",
            str(REPO_ROOT / "scenarios" / "stand.yaml"), str(REPO_ROOT / "models" / "go1" / "go1.xml")]


def tiny_dataset(path: Path) -> Path:
    """8 trajectories of 40 steps (smoothed random actions from home, MuJoCo C), for the training cases."""
    from dynaflow_drake.data.dataset import Dataset, make_meta, save_dataset
    from dynaflow_drake.physics.model import keyframe_state
    from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
    from dynaflow_drake.robot.config import GO1

    if path.exists():
        return path
    rng = np.random.default_rng(0)
    U = np.clip(np.cumsum(rng.normal(0, 0.03, (8, 40, 12)), axis=1), -1, 1)
    home, roll = keyframe_state(GO1), MujocoRollout(GO1)
    X = np.stack([np.concatenate([home[None], roll.rollout(home, u)[:-1]]) for u in U])
    save_dataset(path, Dataset(X.astype(np.float32), np.zeros((8, 40, 3), np.float32), np.zeros((8, 40), np.int32),
                               U.astype(np.float32), make_meta(GO1, seed=0, source="fuzz", expert="random actions",
                                                               precision="float64", created_at="2026-01-01T00:00:00Z")))
    return path


# ------------------------------------------------------------------------------------------ mutation


def _nodes(data, path=()):
    """(path, value) of every node below the root."""
    if isinstance(data, dict):
        for k, v in data.items():
            if k != "_tag" and not str(k).startswith("_"):
                yield path + (k,), v
                yield from _nodes(v, path + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield path + (i,), v
            yield from _nodes(v, path + (i,))


def _set(data, path, value):
    for k in path[:-1]:
        data = data[k]
    data[path[-1]] = value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def mutate(data, rng: random.Random, wrong: list[str]) -> tuple[object, list[str]]:
    """1 to 3 value-level edits of a copy of data; (new data, what was done). A "duplicate" edit is returned as
    a marker and done on the text (a mapping cannot hold a key twice)."""
    data, done = copy.deepcopy(data), []
    for _ in range(rng.randint(1, 3)):
        nodes = list(_nodes(data))
        numbers = [(p, v) for p, v in nodes if _is_number(v)]
        paths = [(p, v) for p, v in nodes if isinstance(v, str) and p and p[-1] in PATH_KEYS]
        maps = [(p, v) for p, v in [((), data), *nodes] if isinstance(v, dict) and [k for k in v if k != "_tag"]]
        op = rng.choice(["non_finite", "out_of_range", "out_of_range", "flip_type", "drop_key", "duplicate_key",
                         "misspell_key", "wrong_path", "nudge", "nudge"])
        if op in ("non_finite", "out_of_range") and numbers:
            p, _ = rng.choice(numbers)
            _set(data, p, rng.choice(NON_FINITE if op == "non_finite" else OUT_OF_RANGE))
        elif op == "nudge" and numbers:  # a plausible value: the case should often pass and run
            p, v = rng.choice(numbers)
            _set(data, p, type(v)(v * rng.uniform(0.5, 1.5)) if v else type(v)(rng.choice([1, 2])))
        elif op == "flip_type" and nodes:
            p, _ = rng.choice(nodes)
            _set(data, p, copy.deepcopy(rng.choice(OTHER_TYPES)))
        elif op in ("drop_key", "misspell_key") and maps:
            p, m = rng.choice(maps)
            key = rng.choice([k for k in m if k != "_tag"])
            value = m.pop(key)
            if op == "misspell_key":
                m[str(key)[:-1] + "z"] = value
        elif op == "wrong_path" and paths:
            p, _ = rng.choice(paths)
            _set(data, p, rng.choice(wrong))
        elif op == "duplicate_key":
            pass
        else:
            continue
        done.append(op)
    return data, done


class _Tagged(dict):
    pass


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Tagged, lambda d, v: d.represent_mapping(v["_tag"], {k: x for k, x in v.items() if k != "_tag"}))


def _tagged(v):
    if isinstance(v, dict):
        out = {k: _tagged(x) for k, x in v.items()}
        return _Tagged(out) if "_tag" in v else out
    return [_tagged(x) for x in v] if isinstance(v, list) else v


def dump(data, duplicate: bool, rng: random.Random) -> str:
    """YAML text of data (tags as !Name), with one top-level line written twice if `duplicate`."""
    text = yaml.dump(_tagged(data), Dumper=_Dumper, sort_keys=False, width=10_000) if data is not None else ""
    lines = text.splitlines()
    top = [i for i, line in enumerate(lines) if line and not line[0].isspace() and not line.startswith("-")]
    if duplicate and top:
        i = rng.choice(top)
        lines.insert(i + 1, lines[i])
    return "\n".join(lines) + "\n"


# -------------------------------------------------------------------------------------------- running


def _argv(kind: str, path: Path, out: Path, dataset: Path, stage: str) -> list[str]:
    if kind == "scenario":
        return ["run", str(path), "--out", str(out), "--no-progress"]
    if kind == "spec":
        scenario = REPO_ROOT / "scenarios" / ("push_recovery.yaml")
        return ["montecarlo", str(scenario), "--spec", str(path), "--out", str(out), "--no-progress"] + \
            (["--trials", "1"] if stage == "run" else [])
    return ["train", "--dataset", str(dataset), "--config", str(path), "--out", str(out)]


def scan(out: Path) -> tuple[dict, dict]:
    """(files written by class, files holding a NaN or infinity by class); a class is the file's name, with the
    step or chunk number of sharded files left out."""
    files, bad = {}, {}
    for f in sorted(p for p in out.rglob("*") if p.is_file()) if out.exists() else []:
        name = f.name if ".msgpack." not in f.name else f.name.split(".msgpack.")[0] + ".msgpack"
        files[name] = files.get(name, 0) + 1
        if not _finite_file(f):
            bad[name] = bad.get(name, 0) + 1
    return files, bad


def _finite_file(f: Path) -> bool:
    def refuse(token):
        raise ValueError(token)

    if f.suffix == ".json":
        try:
            json.loads(f.read_text(), parse_constant=refuse)
        except ValueError:
            return False
    elif f.suffix == ".jsonl":
        try:
            [json.loads(line, parse_constant=refuse) for line in f.read_text().splitlines() if line.strip()]
        except ValueError:
            return False
    elif f.suffix == ".npz":
        with np.load(f, allow_pickle=False) as z:
            return all(np.isfinite(z[k]).all() for k in z.files if z[k].dtype.kind in "fc")
    elif f.suffix in (".yaml", ".md", ".txt"):
        text = f.read_text().lower()
        return not any(t in text for t in (".nan", ".inf", " nan", " inf"))
    return True


REQUIRED = {"scenario": ("summary.json", "scenario.yaml", "log.npz"), "spec": ("summary.json", "results.jsonl", "meta.json"),
            "train_config": ("checkpoint.json", "metrics.jsonl")}


class Harness:
    """Runs cases in this process; the patches that bound the work (and stop it in the preflight stage) are
    applied by `patches(stage)`, a context manager."""

    def __init__(self, root: Path):
        self.root = root
        self.wrong = wrong_files(root / "wrong")
        self.dataset = tiny_dataset(root / "tiny.npz")
        self._planners: dict = {}

    @contextlib.contextmanager
    def patches(self, stage: str):
        from dynaflow_drake.composition import runner as comp_runner
        from dynaflow_drake.composition import scenario as sc
        from dynaflow_drake.composition import station
        from dynaflow_drake.flow import train
        from dynaflow_drake.montecarlo import run as mc_run
        from dynaflow_drake.montecarlo import runner as mc_runner

        saved = [(station, "build_diagram"), (station, "load_scenario_planner"), (comp_runner, "simulate"),
                 (mc_run, "run_trials"), (mc_run, "_run_cells"), (mc_runner, "simulate"), (train, "run_loop"),
                 (train.Trainer, "create")]
        old = [(m, n, vars(m)[n]) for m, n in saved]  # the classmethod itself, not a bound one
        simulate, load, build = comp_runner.simulate, station.load_scenario_planner, station.build_diagram

        def reached(*args, **kwargs):
            raise Reached

        def simulated(scenario, *args, **kwargs):  # a hardware robot is not here to run against
            if not isinstance(scenario.robot, (sc.MujocoGo1, sc.DrakeGo1)):
                raise Reached
            return build(scenario, *args, **kwargs)

        def bounded(built, duration=None, **kwargs):
            return simulate(built, min(built.scenario.duration, RUN_SECONDS), **kwargs)

        def cached_planner(config):  # one compiled planner per checkpoint and flow_steps (a fixed noise seed is an input)
            key = (config.checkpoint, config.flow_steps)
            if key not in self._planners:
                self._planners[key] = load(config)
            return self._planners[key]

        def serial_trials(spec, configs, points, scenario_text, out, trials, workers, progress=True):
            out.mkdir(parents=True, exist_ok=True)
            mc_runner.check_meta(out, spec, scenario_text)
            scenario, planners, records = sc.load_scenario(scenario_text=scenario_text), {}, []
            with open(out / mc_runner.RESULTS, "a") as f:
                for c in configs:
                    for p in points:
                        for i in range(trials):
                            records.append(mc_runner.drake_trial(scenario, spec, c, p, i, planners))
                            mc_runner.append_results(f, records[-1:])
            return records

        try:
            if stage == "preflight":
                for m, n in ((station, "build_diagram"), (mc_run, "run_trials"), (mc_run, "_run_cells"), (train.Trainer, "create")):
                    setattr(m, n, reached)
            else:
                station.build_diagram = simulated
                station.load_scenario_planner = cached_planner
                comp_runner.simulate = mc_runner.simulate = bounded
                mc_run.run_trials = serial_trials
                train.run_loop = reached
            yield
        finally:
            for m, n, v in old:
                setattr(m, n, v)

    def case(self, kind: str, text: str, k: int, rng: random.Random, stage: str) -> Outcome:
        """Run one case (the patches must be applied)."""
        path = self.root / f"{kind}_{k}.yaml"
        path.write_text(text)
        out = self.root / f"out_{kind}_{k}"
        if rng.random() < 0.05:  # --out at an existing file
            out.write_text("x")
        dataset = self.dataset if kind != "train_config" or rng.random() < 0.85 else Path(rng.choice(self.wrong))
        argv = _argv(kind, path, out, dataset, stage)
        err, std = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
                rc = cli.main(argv)
        except Reached:
            rc = None
        except Exception as e:  # anything else reaches the user as a traceback
            return Outcome(kind, "traceback", f"{type(e).__name__}: {str(e)[:300]} | {path}")
        written = [p for p in (out.rglob("*") if out.is_dir() else []) if p.is_file()]
        files, bad = scan(out) if out.is_dir() else ({}, {})
        lines = err.getvalue().strip().splitlines()
        if rc is None:
            result = "accepted" if not written else "partial"
        elif rc == 2:
            one = len(lines) == 1 and lines[0].startswith("dynaflow: error: ")
            result = "refused" if one and not written else "partial"
        elif rc == 0:
            names = {p.name for p in written}
            result = "ran" if all(r in names for r in REQUIRED[kind]) else "partial"
        else:
            result = "partial"
        return Outcome(kind, result, lines[-1][:300] if lines else "", files, bad)


def run(n: int, seed: int, root: Path, stage: str = "preflight", budget_s: float | None = None) -> list[Outcome]:
    """n cases (or fewer, once budget_s seconds have passed), drawn round-robin over the file kinds."""
    rng = random.Random(seed)
    harness = Harness(root)
    bases = base_files()
    kinds = list(bases)
    outcomes, t0 = [], time.perf_counter()
    with harness.patches(stage):
        for k in range(n):
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                break
            kind = kinds[k % len(kinds)]
            name, data = rng.choice(bases[kind])
            mutated, done = mutate(data, rng, harness.wrong)
            text = dump(mutated, "duplicate_key" in done, rng)
            outcomes.append(harness.case(kind, text, k, rng, stage))
    return outcomes


def tally(outcomes: list[Outcome]) -> dict:
    """Counts per kind and result, files written and files with non-finite values per file class."""
    out = {"cases": len(outcomes), "by_kind": {}, "files": {}, "nonfinite_files": {}}
    for o in outcomes:
        by = out["by_kind"].setdefault(o.kind, {})
        by[o.result] = by.get(o.result, 0) + 1
        for name, c in o.files.items():
            out["files"][name] = out["files"].get(name, 0) + c
        for name, c in o.nonfinite.items():
            out["nonfinite_files"][name] = out["nonfinite_files"].get(name, 0) + c
    return out
