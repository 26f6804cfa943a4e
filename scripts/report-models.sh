#!/usr/bin/env bash
# Table 1 at each ball speed and the robustness curves on all four tasks from the evaluations
# scripts/eval-models.sh wrote (no evaluation here; a second or so).
#   bash scripts/report-models.sh DIR [SPEEDS, default 53,60,66]
set -euo pipefail
dir=${1:?usage: report-models.sh DIR [SPEEDS]}
speeds=${2:-53,60,66}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
names=(pi_s pi_u pi_tl pi_il)
labels=(π_S π_U π_TL π_IL)
robust=()
for v in ${speeds//,/ }; do
    cols=()
    for i in "${!names[@]}"; do
        cols+=(--policy "${labels[$i]}=$dir/${names[$i]}-$v.json")
        robust+=(--robustness "${labels[$i]}=$dir/${names[$i]}-$v.json")
    done
    robust+=(--robustness "baseline=$dir/baseline-$v.json")
    "$bin" report --baseline "$dir/baseline-$v.json" "${cols[@]}" --out "$dir/report-$v"
done
"$bin" report "${robust[@]}" --out "$dir/robustness"
