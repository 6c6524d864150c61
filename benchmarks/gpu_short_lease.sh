#!/usr/bin/env bash
# The whole job for a short GPU lease, in one call: a command-rich dataset, then DynaFlow and SA-Rollout side by
# side on one GPU (the same config, data and wall-clock budget), then their EMA weights and metrics into $OUT.
# Usage on the GPU machine from the repository root (wheels installed into /tmp/site, see gpu_job.sh):
#   MINUTES=5 DEADLINE_S=500 bash benchmarks/gpu_short_lease.sh
# DEADLINE_S: seconds after which whatever exists is fetched (the last checkpoint of an unfinished run).
set -uo pipefail
export JOB=${JOB:-/tmp/job} GEN_ARGS=${GEN_ARGS:---preset command_rich}
export CONFIG=${CONFIG:-benchmarks/command_small_b1024.yaml} BASELINE_CONFIG=${BASELINE_CONFIG:-benchmarks/command_small_b1024.yaml}
export TRAIN_MINUTES=${MINUTES:-5} BASELINE_MINUTES=${MINUTES:-5} TRAJECTORIES=${TRAJECTORIES:-4096} GEN_BATCH=${GEN_BATCH:-4096}
mkdir -p "$JOB"
setsid nohup bash -c 'bash benchmarks/gpu_job.sh data && { bash benchmarks/gpu_job.sh train_dynaflow & bash benchmarks/gpu_job.sh train_sa & wait; }' \
  > "$JOB/log" 2>&1 < /dev/null &
until [ "$(grep -c 'end train_' "$JOB/status" 2>/dev/null)" -ge 2 ] || grep -q "end data rc=[1-9]" "$JOB/status" 2>/dev/null \
  || [ $SECONDS -ge "${DEADLINE_S:-500}" ]; do sleep 5; done
bash benchmarks/gpu_fetch.sh dynaflow sa
