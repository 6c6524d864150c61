"""kill -9 during `dynaflow train` and `dynaflow data generate`, then resume, against an uninterrupted run (CPU).

    python benchmarks/kill_resume.py --out runs/kill_resume.json

Each kill point is one run that SIGKILLs itself at a chosen write (inside io.write_bytes_atomic's os.replace: the
temporary file cut to half its bytes first for a "mid" point, or just after the file was replaced for an "after"
point), plus one killed from outside (SIGKILL as soon as a first checkpoint or a second chunk is on disk). After each kill: is every file the run names whole (a checkpoint's
manifest and the shards it lists against their sha256, a dataset's manifest and chunks), and which temporary files
were left. Then the same command again (`train --resume`; `data generate` resumes by itself), and its result
against the uninterrupted run's: checkpoint shards and every logged loss, or every dataset array and the metadata
(but its creation time), bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

TRAIN_CONFIG = "preset: small\nbatch_size: 8\nsteps: 8\nlog_every: 1\ncheckpoint_every: 2\n"
# point -> (file name pattern, which write of it, "mid" | "after")
TRAIN_POINTS = {"mid-weights-shard": (r"weights\.msgpack\..*", 2, "mid"),
                "after-shards-before-manifest": (r"train_state\.msgpack\..*", 2, "after"),
                "mid-manifest": (r"checkpoint\.json", 2, "mid"),
                "mid-metrics": (r"metrics\.jsonl", 3, "mid")}
GENERATE_POINTS = {"mid-chunk": (r"chunk_\d+\.npz", 2, "mid"),
                   "after-chunk-before-manifest": (r"chunk_\d+\.npz", 2, "after"),
                   "mid-manifest": (r"manifest\.json", 3, "mid"),
                   "mid-assembly": (r"data\.npz", 1, "mid"),
                   "after-assembly-before-cleanup": (r"data\.npz", 1, "after")}
GENERATE = ["data", "generate", "--trajectories", "8", "--batch", "2", "--seconds", "0.4", "--warmup-seconds", "0.2",
            "--expert", "scripted", "--seed", "3", "--no-progress"]


def child(point: str, table: str, argv: list[str]) -> int:
    """Run `dynaflow argv` in this process, SIGKILLing it at the point's write."""
    pattern, n, when = (TRAIN_POINTS if table == "train" else GENERATE_POINTS)[point]
    real, seen = os.replace, [0]

    def replace(src, dst):
        if re.fullmatch(pattern, Path(dst).name):
            seen[0] += 1
            if seen[0] == n:
                if when == "mid":
                    os.truncate(src, os.path.getsize(src) // 2)
                    os.kill(os.getpid(), signal.SIGKILL)
                real(src, dst)
                os.kill(os.getpid(), signal.SIGKILL)
        return real(src, dst)

    os.replace = replace
    from dynaflow_drake.cli import main

    return main(argv)


def dynaflow(argv: list[str], point: str | None = None, table: str = "", kill_when: Path | None = None) -> int:
    """The command in a subprocess (killed at `point`, or from here as soon as `kill_when` exists); its return code."""
    cmd = [sys.executable, __file__, "--child", point, table, "--", *argv] if point else [sys.executable, "-m", "dynaflow_drake.cli", *argv]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while kill_when is not None and proc.poll() is None:
        if kill_when.exists():
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.01)
    _, err = proc.communicate()
    if proc.returncode not in (0, -signal.SIGKILL):
        raise RuntimeError(f"{' '.join(argv)}: exit {proc.returncode}: {err[-2000:]}")
    return proc.returncode


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*.tmp")) if folder.exists() else []


def checkpoint_whole(out: Path) -> str:
    """'none' (no manifest yet), 'whole at step N', or what is wrong."""
    from dynaflow_drake.errors import UserInputError
    from dynaflow_drake.flow.checkpoint import MANIFEST, load_checkpoint

    if not (out / MANIFEST).exists():
        return "no checkpoint yet"
    try:
        ckpt = load_checkpoint(out, with_train_state=True)
        rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    except (UserInputError, ValueError, OSError) as e:
        return f"BROKEN: {e}"
    return f"whole at step {ckpt.meta['step']} ({len(rows)} metric rows)"


def dataset_whole(out: Path) -> str:
    from dynaflow_drake.data.dataset import check_arrays, load_dataset, read_manifest, read_npz
    from dynaflow_drake.errors import UserInputError

    parts = out.with_name(out.name + ".parts")
    try:
        if out.exists():
            return f"{out.name} whole ({load_dataset(out).n_trajectories} trajectories)" + (", chunks left" if parts.exists() else "")
        if not (parts / "manifest.json").exists():
            return "nothing written yet"
        manifest = read_manifest(parts)
        for c in manifest["chunks"]:
            check_arrays(read_npz(parts / c["file"]), c["file"])
        return f"{len(manifest['chunks'])} chunks whole in the manifest, {len(list(parts.glob('chunk_*.npz')))} chunk files"
    except (UserInputError, ValueError, OSError) as e:
        return f"BROKEN: {e}"


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def compare_checkpoints(a: Path, b: Path) -> dict:
    """Shards (weights, train state) and every logged loss and gradient norm of two checkpoints."""
    shards = lambda d: {p.name: _digest(p) for p in sorted(d.glob("*.msgpack.*"))}
    rows = lambda d: [(r["step"], r["loss"], r["grad_norm"]) for r in map(json.loads, (d / "metrics.jsonl").read_text().splitlines())]
    manifest = lambda d: {k: v for k, v in json.loads((d / "checkpoint.json").read_text()).items()
                          if k not in ("saved_at", "throughput")}
    return {"shards_identical": shards(a) == shards(b), "losses_identical": rows(a) == rows(b),
            "manifest_identical_but_time_and_throughput": manifest(a) == manifest(b), "leftover": temporaries(b)}


def compare_datasets(a: Path, b: Path) -> dict:
    import numpy as np

    from dynaflow_drake.data.dataset import load_dataset

    x, y = load_dataset(a), load_dataset(b)
    meta = lambda m: {k: v for k, v in m.items() if k != "created_at"}
    return {"arrays_identical": all(np.array_equal(u, v) and u.dtype == v.dtype for u, v in zip(x.arrays().values(), y.arrays().values()))
            and x.arrays().keys() == y.arrays().keys(), "meta_identical_but_created_at": meta(x.meta) == meta(y.meta),
            "leftover": temporaries(b.parent) + (["chunks"] if b.with_name(b.name + ".parts").exists() else [])}


def run_train(root: Path) -> list[dict]:
    import value_fuzz

    dataset = value_fuzz.tiny_dataset(root / "tiny.npz")
    (root / "tiny.yaml").write_text(TRAIN_CONFIG)
    args = lambda out: ["train", "--dataset", str(dataset), "--config", str(root / "tiny.yaml"), "--out", str(out)]
    ref = root / "train_ref"
    t0 = time.perf_counter()
    dynaflow(args(ref))
    rows = [{"point": "uninterrupted", "wall_s": round(time.perf_counter() - t0, 1), "state": checkpoint_whole(ref)}]
    for point in [*TRAIN_POINTS, "external"]:
        out = root / f"train_{point}"
        rc = dynaflow(args(out), point, "train") if point != "external" else dynaflow(args(out), kill_when=out / "loss.png")
        row = {"point": point, "killed": rc == -signal.SIGKILL, "after_kill": checkpoint_whole(out), "temporaries": temporaries(out)}
        dynaflow(args(out) + ["--resume"])
        rows.append(row | {"after_resume": checkpoint_whole(out)} | compare_checkpoints(ref, out))
    return rows


def run_generate(root: Path) -> list[dict]:
    args = lambda out: [*GENERATE, "--out", str(out / "data.npz")]
    ref = root / "gen_ref"
    t0 = time.perf_counter()
    dynaflow(args(ref))
    rows = [{"point": "uninterrupted", "wall_s": round(time.perf_counter() - t0, 1), "state": dataset_whole(ref / "data.npz")}]
    for point in [*GENERATE_POINTS, "external"]:
        out = root / f"gen_{point}"
        rc = dynaflow(args(out), point, "generate") if point != "external" else dynaflow(
            args(out), kill_when=out / "data.npz.parts" / "chunk_00001.npz")
        row = {"point": point, "killed": rc == -signal.SIGKILL, "after_kill": dataset_whole(out / "data.npz"),
               "temporaries": temporaries(out)}
        dynaflow(args(out))
        rows.append(row | {"after_resume": dataset_whole(out / "data.npz")} | compare_datasets(ref / "data.npz", out / "data.npz"))
    return rows


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        return child(sys.argv[2], sys.argv[3], sys.argv[5:])
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--only", choices=("train", "generate"))
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        report = {}
        for name, fn in (("generate", run_generate), ("train", run_train)):
            if args.only in (None, name):
                report[name] = fn(Path(tmp))
                print(json.dumps(report[name], indent=1), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
