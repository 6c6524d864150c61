#!/usr/bin/env bash
# Training-throughput levers, one at a time, on one GPU (the table in docs/training.md). The training benches compile in parallel (compiles are host-CPU work) and time their steps
# one at a time under a file lock, so no two timed loops share the GPU.
# Usage on the GPU machine from the repository root, wheels installed and PYTHONPATH set (see gpu_job.sh):
#   bash benchmarks/gpu_throughput.sh OUT_DIR
# Writes OUT_DIR/bench_train.jsonl (one JSON object per lever) and prints the table.
set -uo pipefail
out=${1:?usage: gpu_throughput.sh OUT_DIR}
mkdir -p "$out/configs"
D="python3 -m dynaflow_drake.cli"
# lever name -> training config (YAML over a preset); each row changes one thing against the row above it
declare -A levers=(
  [a_paper_b1024]="preset: default"
  [b_batch4096]="{preset: default, batch_size: 4096}"
  [c_bf16]="{preset: default, batch_size: 4096, network_dtype: bfloat16}"
  [d_unroll4]="{preset: default, batch_size: 4096, network_dtype: bfloat16, phi_unroll: 4}"
  [f_batch8192]="{preset: default, batch_size: 8192, network_dtype: bfloat16, phi_unroll: 4}"
)
: > "$out/bench_train.jsonl"
for name in "${!levers[@]}"; do
  echo "${levers[$name]}" > "$out/configs/$name.yaml"
  ( $D bench train --config "$out/configs/$name.yaml" --steps "${STEPS:-30}" --lock "$out/lock" > "$out/$name.json" 2> "$out/$name.err" \
    && python3 -c "import json,sys; r=json.load(open(sys.argv[1])); r['lever']=sys.argv[2]; print(json.dumps(r))" "$out/$name.json" "$name" >> "$out/bench_train.jsonl" ) &
done
wait
sort -o "$out/bench_train.jsonl" "$out/bench_train.jsonl"
python3 - "$out/bench_train.jsonl" <<'PY'
import json, sys
print(f"{'lever':<16}{'batch':>7}{'dtype':>10}{'unroll':>7}{'step ms':>9}{'windows/s':>11}{'compile s':>10}{'peak GiB':>9}{'min/25.6M':>10}")
for line in open(sys.argv[1]):
    r = json.loads(line)
    peak = (r["peak_device_bytes"] or 0) / 2**30
    print(f"{r['lever']:<16}{r['batch_size']:>7}{r['network_dtype']:>10}{r['phi_unroll']:>7}{r['step_ms']:>9.1f}"
          f"{r['windows_per_s']:>11.0f}{r['compile_s']:>10.1f}{peak:>9.1f}{r['minutes_per_paper_budget']:>10.1f}")
PY
