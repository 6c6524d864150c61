#!/usr/bin/env bash
# Copy what a running benchmarks/gpu_job.sh has made so far into $OUT (the device tool brings $OUT back):
# the status log, every run's metrics.jsonl and, for the runs named, their EMA weights (manifest + shards).
# Usage: bash benchmarks/gpu_fetch.sh [--wait PATTERN SECONDS] [RUN...]
#   --wait: first block until PATTERN appears in $JOB/status, at most SECONDS.
set -uo pipefail
JOB=${JOB:-/tmp/job}
export PYTHONPATH=/tmp/site:$PWD
if [ "${1:-}" = "--wait" ]; then
  pattern=$2; deadline=$((SECONDS + $3)); shift 3
  until grep -q "$pattern" "$JOB/status" 2>/dev/null || [ $SECONDS -ge $deadline ]; do sleep 5; done
fi
cp "$JOB/status" "$OUT/status.txt" 2>/dev/null
tail -c 4000 "$JOB"/log* 2>/dev/null
for f in "$JOB"/*.json "$JOB"/*.txt; do [ -f "$f" ] && cp "$f" "$OUT/"; done
for run in "$@"; do
  [ -d "$JOB/$run" ] || { echo "no run $run yet"; continue; }
  python3 -c "import sys; from pathlib import Path; from dynaflow_drake.flow.checkpoint import export_weights; export_weights(Path(sys.argv[1]), Path(sys.argv[2]))" \
    "$JOB/$run" "$OUT/$run" && cp "$JOB/$run/metrics.jsonl" "$OUT/$run/" && echo "exported $run: $(ls "$OUT/$run" | tr '\n' ' ')"
done
