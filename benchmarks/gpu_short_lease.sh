#!/usr/bin/env bash
# One short GPU lease, started in one call and left running under setsid (bring results back with gpu_fetch.sh):
#   1. the command-rich dataset (TRAJECTORIES, default 12,000) from the shipped expert, then the throughput levers
#      of gpu_throughput.sh and Φ against bare mjx.step (bench_physics), each timing the GPU alone under a lock;
#   2. DynaFlow and SA-Rollout at the default size and DynaFlow at the small size, side by side on the GPU with the
#      same recipe, data and wall-clock budget (MINUTES each). The recipe is CONFIG (default command-fast, batch
#      4,096) when the levers ran it and three copies fit the card's memory; else the same recipe at batch 1,024.
# Usage on the GPU machine from the repository root (wheels in .whl/, see gpu_job.sh):
#   MINUTES=13 bash benchmarks/gpu_short_lease.sh        # returns at once; $JOB/status tells the stages
# LEVERS=0 skips step 1's timing (a dry run on a CPU: TRAJECTORIES=8 MINUTES=1 STEPS=2 LEVERS=0).
set -uo pipefail
export JOB=${JOB:-/tmp/job} GEN_ARGS=${GEN_ARGS:---preset command_rich} TRAJECTORIES=${TRAJECTORIES:-12000}
export TRAIN_MINUTES=${MINUTES:-13} BASELINE_MINUTES=${MINUTES:-13}
mkdir -p "$JOB/tp"
cat > "$JOB/command_b1024.yaml" <<'YAML'
{preset: command-fast, batch_size: 1024, learning_rate: 2.0e-4, warmup_steps: 0, ema_decay: 0.995,
 network_dtype: float32, phi_unroll: 1}
YAML
cat > "$JOB/pick_config.py" <<'PY'
"""Print the training config for three runs side by side: CONFIG if its lever ran and 3 copies fit, else batch 1,024."""
import json, os, sys
fast, fallback, levers = sys.argv[1:4]
card = float(os.environ.get("CARD_GIB", "75"))
rows = [json.loads(line) for line in open(levers)] if os.path.exists(levers) else []
row = next((r for r in rows if r["lever"] == "d_unroll4"), None)
fits = row is not None and 3 * (row["peak_device_bytes"] or 0) / 2**30 < 0.9 * card
print(fast if fits else fallback)
PY
job() {
  if [ "${LEVERS:-1}" = 1 ]; then
    flock "$JOB/tp/lock" bash benchmarks/gpu_job.sh data &
    sleep 2
    bash benchmarks/gpu_throughput.sh "$JOB/tp" > "$JOB/throughput.txt" 2>&1
    wait
    grep -q "end data rc=0" "$JOB/status" || exit 1
    flock "$JOB/tp/lock" bash benchmarks/gpu_job.sh bench_physics
    CONFIG=$(python3 "$JOB/pick_config.py" "${CONFIG:-command-fast}" "$JOB/command_b1024.yaml" "$JOB/tp/bench_train.jsonl")
  else
    bash benchmarks/gpu_job.sh data || exit 1
    CONFIG=$JOB/command_b1024.yaml
  fi
  echo "$(date +%T) training config $CONFIG" >> "$JOB/status"
  export CONFIG BASELINE_CONFIG=$CONFIG
  if [ -f "$CONFIG" ]; then  # the batch-1,024 file: the same keys at the small size
    python3 -c "import json, sys, yaml; d = yaml.safe_load(open(sys.argv[1])); d['model'] = 'small'; print(json.dumps(d))" "$CONFIG" > "$JOB/small.yaml"
  else
    echo "{preset: $CONFIG, model: small}" > "$JOB/small.yaml"
  fi
  bash benchmarks/gpu_job.sh train_dynaflow &
  bash benchmarks/gpu_job.sh train_sa &
  SMALL_CONFIG=$JOB/small.yaml bash benchmarks/gpu_job.sh train_dynaflow_small &
  wait
  echo "$(date +%T) lease job done" >> "$JOB/status"
}
export -f job
setsid nohup bash -c job > "$JOB/log" 2>&1 < /dev/null &
echo "started the lease job (pid $!); status in $JOB/status"
