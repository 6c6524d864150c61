#!/usr/bin/env bash
# Bring what a running benchmarks/gpu_job.sh has made so far back through $OUT (which comes back to the caller):
# the status log, the JSON/text reports and, for the runs named, their EMA weights (manifest + shards) and
# metrics.jsonl, as one tar split into $OUT/bundle.tar.NNN parts of at most 15 MiB (a call brings back at most
# 8 files, 64 MiB). Unpack where they land with: cat bundle.tar.* | tar x -C DIR
# Usage: bash benchmarks/gpu_fetch.sh [--wait PATTERN SECONDS] [RUN...]
#   --wait: first block until PATTERN appears in $JOB/status, at most SECONDS.
set -uo pipefail
JOB=${JOB:-/tmp/job}
export PYTHONPATH=/tmp/site:$PWD
if [ "${1:-}" = "--wait" ]; then
  pattern=$2; deadline=$((SECONDS + $3)); shift 3
  until grep -q "$pattern" "$JOB/status" 2>/dev/null || [ $SECONDS -ge $deadline ]; do sleep 5; done
fi
stage=$(mktemp -d)
cp "$JOB/status" "$stage/status.txt" 2>/dev/null
tail -c 4000 "$JOB"/log* 2>/dev/null
for f in "$JOB"/*.json "$JOB"/*.txt "$JOB"/tp/*.json*; do [ -f "$f" ] && cp "$f" "$stage/"; done
for run in "$@"; do
  [ -d "$JOB/$run" ] || { echo "no run $run yet"; continue; }
  python3 -c "import sys; from pathlib import Path; from dynaflow_drake.flow.checkpoint import export_weights; export_weights(Path(sys.argv[1]), Path(sys.argv[2]))" \
    "$JOB/$run" "$stage/$run" && cp "$JOB/$run/metrics.jsonl" "$stage/$run/" && echo "exported $run: $(ls "$stage/$run" | tr '\n' ' ')"
done
tar cf - -C "$stage" . | split -b 15M -d -a 3 - "$OUT/bundle.tar."
ls -l "$OUT"
