#!/usr/bin/env bash
# The full closed-loop grid of one checkpoint at the ablation's controller settings, into OUT/apcN[_ensM].
#   benchmarks/recipe_ablation/grid.sh CHECKPOINT OUT [SETTING ...]   (default settings: apc5 apc1_ens4 apc3)
set -euo pipefail
ck=$1; out=$2; shift 2
settings=${*:-apc5 apc1_ens4 apc3}
for s in $settings; do
  apc=${s#apc}; apc=${apc%%_*}; ens=1
  [[ $s == *_ens* ]] && ens=${s##*_ens}
  [ -f "$out/$s/results.json" ] && continue  # resumable
  .venv/bin/dynaflow benchmark closed-loop --checkpoint "DynaFlow=$ck" --grid full --actions-per-plan "$apc" \
      --ensemble-plans "$ens" --out "$out/$s" --no-progress | tail -1
done
