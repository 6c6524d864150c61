#!/usr/bin/env bash
# One GPU lease's retraining job: the command-rich dataset, the throughput levers, DynaFlow (command-fast)
# alone on the GPU, then the SA baseline (default-fast) at the same size, data and budget.
#   stage 1, in parallel: `data` and `expert_eval` (each holding $JOB/tp/lock while it uses the GPU) and the
#            lever benches of gpu_throughput.sh (they compile now and time one at a time under the same lock);
#   stage 2: train_dynaflow with CONFIG=command-fast, Φ against bare mjx.step, then (WITH_SA=1, the default)
#            train_sa with BASELINE_CONFIG=default-fast. LEVERS=0 skips the lever benches and bench_physics.
# Usage on the GPU machine from the repository root, wheels installed into /tmp/site first (see gpu_job.sh;
# the copies of gpu_job.sh started here must not install them concurrently):
#   setsid nohup bash benchmarks/gpu_retrain.sh > /tmp/job/log 2>&1 &
# then bring weights back with benchmarks/gpu_fetch.sh dynaflow (and sa in a second call: 64 MiB per call).
set -uo pipefail
export JOB=${JOB:-/tmp/job} GEN_ARGS=${GEN_ARGS:---preset command_rich}
export CONFIG=${CONFIG:-command-fast} BASELINE_CONFIG=${BASELINE_CONFIG:-default-fast}
export TRAIN_MINUTES=${TRAIN_MINUTES:-13} BASELINE_MINUTES=${BASELINE_MINUTES:-6}
mkdir -p "$JOB/tp"
lock="$JOB/tp/lock"
flock "$lock" bash benchmarks/gpu_job.sh data &
data=$!
sleep 1
flock "$lock" bash benchmarks/gpu_job.sh expert_eval &
levers=
if [ "${LEVERS:-1}" = 1 ]; then
  bash benchmarks/gpu_throughput.sh "$JOB/tp" > "$JOB/throughput.txt" 2>&1 &
  levers=$!
fi
wait $data || { echo "data failed"; exit 1; }
[ -n "$levers" ] && wait $levers
bash benchmarks/gpu_job.sh train_dynaflow
[ "${LEVERS:-1}" = 1 ] && bash benchmarks/gpu_job.sh bench_physics
[ "${WITH_SA:-1}" = 1 ] && bash benchmarks/gpu_job.sh train_sa
wait
