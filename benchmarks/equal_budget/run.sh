#!/usr/bin/env bash
# The push Monte Carlo at equal budget (docs/montecarlo.md): DynaFlow and SA-Rollout trained from scratch on the same
# data, config, batch, steps and seed, then the paper's push grid, the same pushes at the shipped setting, and the
# full closed-loop grid. About 30 minutes on a 2-core CPU. Each step is skipped when its output is already there.
set -euo pipefail
cd "$(dirname "$0")/../.."
here=benchmarks/equal_budget
[ -e data/cr12000_final ] || dynaflow data generate --preset command_rich --trajectories 12000 --seconds 5 --batch 500 --seed 0 --out data/cr12000_final
steps=2000
for method in sa dynaflow; do
  out=runs/table31/$method resume=
  if [ -e $out/checkpoint.json ]; then  # a killed training resumes; a finished one is kept
    [ "$(python3 -c "import json; print(json.load(open('$out/checkpoint.json'))['step'])")" -ge $steps ] && continue
    resume=--resume
  fi
  dynaflow train --dataset data/cr12000_final --config command-small --method $method --steps $steps --cpu-devices 2 \
    --out $out $resume
done
[ -e runs/table31/mc_paper/summary.json ] || dynaflow montecarlo scenarios/push_recovery.yaml --backend batched \
  --spec $here/push_paper.yaml --out runs/table31/mc_paper
[ -e runs/table31/mc_ensemble/summary.json ] || dynaflow montecarlo scenarios/push_recovery.yaml --backend batched \
  --spec $here/push_ensemble.yaml --set controller.ensemble_plans=2 --out runs/table31/mc_ensemble
[ -e runs/table31/grid_ensemble/results.json ] || dynaflow benchmark closed-loop --checkpoint DynaFlow=runs/table31/dynaflow \
  --checkpoint SA-Rollout=runs/table31/sa --ensemble-plans 2 --out runs/table31/grid_ensemble
