"""The CPU training-throughput levers, one at a time: `dynaflow bench train` in a fresh process per lever.

XLA flags are read when JAX starts, so each lever runs as its own process; the table prints wall step time,
this process's CPU time per step (all threads: it moves less than the wall time when other jobs share the
machine), windows/s and compile time, with the machine's load average before each run. docs/training.md
("Throughput on the CPU") holds the measured table.

    .venv/bin/python benchmarks/cpu_throughput.py [--config command-small] [--steps 20] [--only LABEL ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

TWO = "--xla_force_host_platform_device_count=2"
# (label, XLA flags, extra bench arguments, training-config keys over the --config preset)
LEVERS = [
    ("baseline (1 device, batch 64)", "", [], {}),
    ("batch 128", "", ["--batch-size", "128"], {}),
    ("2 CPU devices (data parallel), batch 64", TWO, [], {}),
    ("2 CPU devices, batch 128", TWO, ["--batch-size", "128"], {}),
    ("2 CPU devices, Eigen single-threaded", f"{TWO} --xla_cpu_multi_thread_eigen=false", [], {}),
    ("2 CPU devices, Φ unrolled x2", TWO, [], {"phi_unroll": 2}),
    ("2 CPU devices, bfloat16 network", TWO, [], {"network_dtype": "bfloat16"}),
    ("2 CPU devices, network d_model 192 (2.2 M parameters)", TWO, [],
     {"model": {"d_model": 192, "num_heads": 4, "depth": 3, "cond_hidden": 256, "time_freqs": 64}}),
]


def bench(flags: str, args: list[str], config: str, steps: int, keys: dict) -> dict:
    """One `dynaflow bench train` run in a fresh process with these XLA flags and config keys; its JSON result."""
    env = {**os.environ, "XLA_FLAGS": flags}
    with tempfile.TemporaryDirectory() as tmp:
        if keys:
            path = Path(tmp) / "config.yaml"
            path.write_text(json.dumps({"preset": config, **keys}))  # JSON is YAML
            config = str(path)
        cmd = [sys.executable, "-m", "dynaflow_drake.cli", "bench", "train", "--config", config, "--steps", str(steps), *args]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="command-small")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--only", nargs="*", help="run only the levers whose label contains one of these strings")
    a = p.parse_args()
    print("| lever | step (ms) | CPU per step (ms) | windows/s | CPU ms per window | compile (s) | load before |")
    print("|---|---|---|---|---|---|---|")
    for label, flags, args, keys in LEVERS:
        if a.only and not any(s in label for s in a.only):
            continue
        load = os.getloadavg()[0]
        r = bench(flags, args, a.config, a.steps, keys)
        print(f"| {label} | {r['step_ms']:.0f} | {r['cpu_ms_per_step']:.0f} | {r['windows_per_s']:.0f} | "
              f"{r['cpu_ms_per_step'] / r['batch_size']:.2f} | {r['compile_s']:.0f} | {load:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
