#!/usr/bin/env bash
# Table 1 of the push-strength curriculum study's committed sessions at the stronger pushes
# (issue #25 item 1): the walking engine and both sessions of each arm in ARMS (default "fixed
# ramp": the fixed 53 m/s arm and the 53 -> 70 ramp; "curriculum" and "ramp100" also exist) at
# each speed of SPEEDS (default "60 66"), to 20 falls or 1M steps, seed 3, as at 53 m/s; then one
# report per speed pooling each arm's two sessions. The engine is evaluated here too, so every
# column runs under the same dynamics. Resumable: kept results are reused.
#   [ARMS="fixed ramp"] [SPEEDS="60 66"] bash scripts/curriculum-speeds.sh OUT_DIR
set -euo pipefail
out=${1:?usage: curriculum-speeds.sh OUT_DIR}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
read -r -a arms <<< "${ARMS:-fixed ramp}"
read -r -a speeds <<< "${SPEEDS:-60 66}"
mkdir -p "$out/eval"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/speeds.log"; }
evaluate() { # name policy speed
    local f=$out/eval/$1-$3.json
    [ -f "$f" ] && return 0
    log "eval $1 at $3 m/s"
    "$bin" eval --policy "$2" --push-speed "$3" --until-falls 20 --max-steps 1000000 --seed 3 \
        --out "$f.tmp" >> "$out/speeds.log" 2>&1
    mv "$f.tmp" "$f"
}
for v in "${speeds[@]}"; do
    evaluate baseline baseline "$v"
    cols=()
    for arm in "${arms[@]}"; do
        for k in 0 1; do
            [ -d "$here/models/study-curriculum/$arm-$k" ] || { echo "no arm $arm-$k in models/study-curriculum" >&2; exit 2; }
            evaluate "$arm-$k" "$here/models/study-curriculum/$arm-$k" "$v"
            cols+=(--policy "$arm=$out/eval/$arm-$k-$v.json")
        done
    done
    "$bin" report --baseline "$out/eval/baseline-$v.json" "${cols[@]}" --out "$out/report-$v"
done
log "done"
