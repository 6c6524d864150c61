"""The value-level fuzzer at full size, doing the work of every accepted case (tests/value_fuzz.py says how it is
bounded): `python benchmarks/value_fuzz.py --cases 2100 --out runs/value_fuzz.json`. Prints, and writes, the counts
per file kind and result, the files written per class and those holding a NaN or infinity (none expected)."""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import value_fuzz  # noqa: E402  (the engine lives with the tests)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cases", type=int, default=2100)
    p.add_argument("--seed", type=int, default=33)
    p.add_argument("--stage", choices=("preflight", "run"), default="run")
    p.add_argument("--out", type=Path, default=None, help="also write the tally and every bad case as JSON")
    args = p.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as root:
        outcomes = value_fuzz.run(args.cases, args.seed, Path(root), args.stage)
    summary = value_fuzz.tally(outcomes) | {"wall_s": round(time.perf_counter() - t0, 1), "stage": args.stage,
                                           "seed": args.seed}
    bad = [o.__dict__ for o in outcomes if o.result in ("traceback", "partial") or o.nonfinite]
    print(json.dumps(summary, indent=1))
    for o in bad:
        print("BAD", o)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({**summary, "bad": bad}, indent=1) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
