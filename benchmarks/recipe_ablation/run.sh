#!/usr/bin/env bash
# The recipe ablation (docs/training.md): each config fine-tunes the shipped planner for STEPS more steps on DATA
# (--init-from), then runs the full grid at the ablation's settings. Resumable: finished parts are skipped.
#   benchmarks/recipe_ablation/run.sh DATA OUT [CONFIG ...]   (default: every benchmarks/recipe_ablation/*.yaml)
# A config with mix_fraction trains with --mix OUT/recovery/recovery.npz, made first from the shipped planner.
set -euo pipefail
data=$1; out=$2; shift 2
here=benchmarks/recipe_ablation
shipped=models/checkpoints/dynaflow_go1
steps=${STEPS:-1000}
total=$(( $(python3 -c "import json; print(json.load(open('$shipped/checkpoint.json'))['step'])") + steps ))
configs=${*:-$(ls $here/*.yaml)}
mkdir -p "$out"
$here/grid.sh "$shipped" "$out/shipped"
for config in $configs; do
  name=$(basename "$config" .yaml)
  run="$out/$name/checkpoint"
  if [ ! -f "$run/checkpoint.json" ] || [ "$(python3 -c "import json; print(json.load(open('$run/checkpoint.json'))['step'])")" -lt "$total" ]; then
    if [ -f "$run/checkpoint.json" ]; then resume=--resume; else resume="--init-from $shipped"; fi
    mix=""
    if grep -q "^mix_fraction" "$config"; then
      [ -f "$out/recovery/recovery.npz" ] || .venv/bin/dynaflow benchmark recovery-data --checkpoint "$shipped" \
          --out "$out/recovery" --no-progress
      mix="--mix $out/recovery/recovery.npz"
    fi
    .venv/bin/dynaflow train --dataset "$data" --config "$config" --steps "$total" --out "$run" $resume $mix --cpu-devices 2
  fi
  $here/grid.sh "$run" "$out/$name"
done
