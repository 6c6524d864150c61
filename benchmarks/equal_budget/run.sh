#!/usr/bin/env bash
# The push Monte Carlo at equal budget (docs/montecarlo.md): DynaFlow and SA-Rollout trained from scratch on the same
# data, config, batch, steps and seed, then the paper's push grid, the same pushes at the shipped setting and
# replanning every tick, and the full closed-loop grid. Each step is skipped when its output is already there.
#   benchmarks/equal_budget/run.sh                                  # 2,000 steps into runs/table31 (about 30 min)
#   STEPS=6000 OUT=runs/table31_6k benchmarks/equal_budget/run.sh   # 6,000 steps (about 50 min on a 2-core CPU)
set -euo pipefail
cd "$(dirname "$0")/../.."
here=benchmarks/equal_budget steps=${STEPS:-2000} runs=${OUT:-runs/table31}
[ -e data/cr12000_final ] || dynaflow data generate --preset command_rich --trajectories 12000 --seconds 5 --batch 500 --seed 0 --out data/cr12000_final
for method in sa dynaflow; do
  out=$runs/$method resume=
  if [ -e $out/checkpoint.json ]; then  # a killed or shorter training resumes (exactly: docs/training.md); a finished one is kept
    [ "$(python3 -c "import json; print(json.load(open('$out/checkpoint.json'))['step'])")" -ge $steps ] && continue
    resume=--resume
  fi
  dynaflow train --dataset data/cr12000_final --config command-small --method $method --steps $steps --cpu-devices 2 \
    --out $out $resume
done
methods="--method dynaflow=$runs/dynaflow --method sa=$runs/sa"
[ -e $runs/mc_paper/summary.json ] || dynaflow montecarlo scenarios/push_recovery.yaml --backend batched \
  --spec $here/push_paper.yaml $methods --out $runs/mc_paper
[ -e $runs/mc_ensemble/summary.json ] || dynaflow montecarlo scenarios/push_recovery.yaml --backend batched \
  --spec $here/push_ensemble.yaml $methods --set controller.ensemble_plans=2 --out $runs/mc_ensemble
[ -e $runs/mc_50hz/summary.json ] || dynaflow montecarlo scenarios/push_recovery.yaml --backend batched \
  --spec $here/push_50hz.yaml $methods --set controller.ensemble_plans=4 --out $runs/mc_50hz
[ -e $runs/grid_ensemble/results.json ] || dynaflow benchmark closed-loop --checkpoint DynaFlow=$runs/dynaflow \
  --checkpoint SA-Rollout=$runs/sa --out $runs/grid_ensemble
