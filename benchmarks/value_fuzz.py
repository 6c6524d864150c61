"""The value-level fuzzer at full size, doing the work of every accepted case (tests/value_fuzz.py says how it is
bounded): `python benchmarks/value_fuzz.py --cases 2100 --out runs/value_fuzz.json`. Prints, and writes, the counts
per file kind and result, the files written per class and those holding a NaN or infinity (none expected).
The cases run in processes of --per-process cases each (one process of them all grows past this machine's
memory with the planners and traced functions it keeps)."""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import value_fuzz  # noqa: E402  (the engine lives with the tests)


def chunk(n: int, seed: int, stage: str) -> dict:
    """n cases of seed in this process: the tally and every bad case."""
    with tempfile.TemporaryDirectory() as root:
        outcomes = value_fuzz.run(n, seed, Path(root), stage)
    return value_fuzz.tally(outcomes) | {"bad": [o.__dict__ for o in outcomes if o.result in ("traceback", "partial") or o.nonfinite]}


def merge(parts: list[dict]) -> dict:
    out = {"cases": 0, "by_kind": {}, "files": {}, "nonfinite_files": {}, "bad": []}
    for p in parts:
        out["cases"] += p["cases"]
        out["bad"] += p["bad"]
        for kind, counts in p["by_kind"].items():
            for result, c in counts.items():
                out["by_kind"].setdefault(kind, {})[result] = out["by_kind"].get(kind, {}).get(result, 0) + c
        for key in ("files", "nonfinite_files"):
            for name, c in p[key].items():
                out[key][name] = out[key].get(name, 0) + c
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cases", type=int, default=2100)
    p.add_argument("--per-process", type=int, default=300)
    p.add_argument("--seed", type=int, default=33)
    p.add_argument("--stage", choices=("preflight", "run"), default="run")
    p.add_argument("--out", type=Path, default=None, help="also write the tally and every bad case as JSON")
    p.add_argument("--chunk", type=int, nargs=2, metavar=("N", "SEED"), help=argparse.SUPPRESS)  # one process's share
    args = p.parse_args()
    if args.chunk:
        print(json.dumps(chunk(*args.chunk, args.stage)))
        return 0
    t0, parts = time.perf_counter(), []
    for i, start in enumerate(range(0, args.cases, args.per_process)):
        n = min(args.per_process, args.cases - start)
        done = subprocess.run([sys.executable, __file__, "--chunk", str(n), str(1000 * args.seed + i), "--stage", args.stage],
                              capture_output=True, text=True)
        if done.returncode != 0:  # a crash of the process: its cases count as bad
            parts.append({"cases": n, "by_kind": {}, "files": {}, "nonfinite_files": {},
                          "bad": [{"process": i, "exit": done.returncode, "stderr": done.stderr[-2000:]}]})
        else:
            parts.append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(f"process {i}: {parts[-1]['cases']} cases, {len(parts[-1]['bad'])} bad, {time.perf_counter() - t0:.0f} s", flush=True)
    summary = merge(parts) | {"wall_s": round(time.perf_counter() - t0, 1), "stage": args.stage, "seed": args.seed}
    print(json.dumps({k: v for k, v in summary.items() if k != "bad"}, indent=1))
    for o in summary["bad"]:
        print("BAD", o)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=1) + "\n")
    return 1 if summary["bad"] else 0


if __name__ == "__main__":
    sys.exit(main())
