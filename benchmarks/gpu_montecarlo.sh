#!/usr/bin/env bash
# Push-recovery Monte Carlo with the batched backend (one GPU, or small on a CPU with TRIALS=N).
#   cell: one cell alone, the timing figure (DynaFlow, 5 actions per plan, 1 flow step; the spec's 1000 trials)
#   grid: the shipped spec's whole grid, both methods, into its own folder (stopped after TIMEOUT s)
# Usage from the repository root (on the GPU machine: wheels installed, PYTHONPATH set):
#   bash benchmarks/gpu_montecarlo.sh cell|grid [TIMEOUT_S]      # writes $MC/{cell,grid}/, $MC/times.txt
set -uo pipefail
MC=${MC:-/tmp/mc}
D="python3 -m dynaflow_drake.cli"
mkdir -p "$MC"
timed() {  # timed LABEL COMMAND...: run it, append "LABEL: seconds rc" to times.txt
  local label=$1 start=$EPOCHREALTIME rc; shift
  "$@"; rc=$?
  echo "$label: $(awk "BEGIN{print $EPOCHREALTIME - $start}") s rc=$rc" | tee -a "$MC/times.txt"
}
case ${1:-} in
  cell)
    python3 - "$MC/cell_spec.yaml" <<'PY'
import sys, yaml
spec = yaml.safe_load(open("scenarios/montecarlo/push_recovery.yaml"))
spec.update(grid={"actions_per_plan": [5], "flow_steps": [1]}, methods={"dynaflow": spec["methods"]["dynaflow"]})
yaml.safe_dump(spec, open(sys.argv[1], "w"))
PY
    timed "one cell (process start and compile included)" $D montecarlo scenarios/push_recovery.yaml \
      --spec "$MC/cell_spec.yaml" --backend batched ${TRIALS:+--trials $TRIALS} --out "$MC/cell" --no-progress > "$MC/cell.txt" 2>&1
    cat "$MC/cell.txt" ;;
  grid)
    timed "whole grid of the shipped spec" timeout "${2:-300}" $D montecarlo scenarios/push_recovery.yaml \
      --backend batched ${TRIALS:+--trials $TRIALS} --out "$MC/grid" --no-progress > "$MC/grid.txt" 2>&1
    cat "$MC/grid.txt" ;;
  *) echo "usage: $0 cell|grid [TIMEOUT_S]"; exit 2 ;;
esac
