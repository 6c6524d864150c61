#!/usr/bin/env bash
# Push-recovery Monte Carlo with the batched backend (one GPU, or small on a CPU with TRIALS=N).
#   cell: one cell alone, the timing figure (DynaFlow, 5 actions per plan, 1 flow step; the spec's 1000 trials)
#   grid: the shipped spec's whole grid, both methods, into its own folder (stopped after TIMEOUT s)
# Usage from the repository root (on the GPU machine: wheels installed, PYTHONPATH set). The scenario layer
# needs pydrake: carry the drake cp312 wheel with the mujoco ones (mujoco-mjx repacked without its test_data
# keeps them under the 64 MiB carry) and the Debian packages libglib2.0-0, libx11-6, libsm6, libxt6, libice6,
# libxext6, libxrender1, libgl1, libglx0, libglvnd0, libxcb1, libxau6, libxdmcp6, libbsd0, libmd0; there:
#   for f in .debs/*.deb; do dpkg -x $f /tmp/debroot; done
#   for l in /tmp/debroot/usr/lib/x86_64-linux-gnu/*.so.*; do ldconfig -p | grep -q "$(basename $l)" || ln -sf $l /tmp/extralib/; done
#   export LD_LIBRARY_PATH=/tmp/extralib
# (Measured that way on an H100 before the 41 MB default checkpoint was committed; with it in the tree the
# drake wheel, 42 MB, no longer fits the 64 MiB a device call carries: strip pydrake to what the scenario needs.)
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
