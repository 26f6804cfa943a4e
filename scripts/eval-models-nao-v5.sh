#!/usr/bin/env bash
# Table 1 of the real-NAO profile's committed policies (models/nao-v5/) and the engine alone on
# that profile, at its calibrated 31 m/s (docs/experiments/nao-v5/nao-v5.toml): each task until
# 20 falls or 1M steps, seed 3, as scripts/nao-v5.sh evaluates them after training; then the
# report. Resumable: an existing JSON is kept. SPEED=V evaluates every push at V m/s instead
# (files and report named after it), for a stronger-push Table 1.
#   [SPEED=45] bash scripts/eval-models-nao-v5.sh OUT_DIR
set -euo pipefail
out=${1:?usage: eval-models-nao-v5.sh OUT_DIR}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
cfg=$here/docs/experiments/nao-v5/nao-v5.toml
mkdir -p "$out/eval"
speed=${SPEED:-}
suffix=${speed:+-$speed}
at=(); [ -z "$speed" ] || at=(--push-speed "$speed")
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/eval-models-nao-v5.log"; }
for p in baseline pi_u pi_il pi_s; do
    f=$out/eval/$p$suffix.json
    [ -f "$f" ] && continue
    log "eval $p (nao-v5, ${speed:-31} m/s)"
    if [ "$p" = baseline ]; then args=(--policy baseline --config "$cfg"); else args=(--policy "$here/models/nao-v5/$p"); fi
    "$bin" eval "${args[@]}" "${at[@]}" --until-falls 20 --max-steps 1000000 --seed 3 --out "$f.tmp" \
        >> "$out/eval-models-nao-v5.log" 2>&1
    mv "$f.tmp" "$f"
done
"$bin" report --baseline "$out/eval/baseline$suffix.json" --policy "π_S=$out/eval/pi_s$suffix.json" \
    --policy "π_U=$out/eval/pi_u$suffix.json" --policy "π_IL=$out/eval/pi_il$suffix.json" --out "$out/report$suffix"
log "done"
