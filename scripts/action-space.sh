#!/usr/bin/env bash
# The action-space study (issue #25 item 2): RAU at an equal budget with the policy moving
# the ankles only, the hips only, RAS's 10 hip/ankle residuals, or all 12 leg joints
# (docs/experiments/action-space/*.toml); two sessions each (seeds 61, 62), then each
# session's capability map (16 directions, as scripts/capability-map.sh) and Table 1 at 53 m/s
# to 20 falls or 1M steps. Resumable: experiments continue, kept results are reused.
#   bash scripts/action-space.sh OUT_DIR [STEPS, default 1000000]
set -euo pipefail
out=${1:?usage: action-space.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
sets=(ankle hips hip legs)
mkdir -p "$out"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/action-space.log"; }
for set in "${sets[@]}"; do
    log "train $set"
    "$bin" experiment --task rau --config "$here/docs/experiments/action-space/$set.toml" --repeats 2 \
        --steps "$steps" --seed 61 --out "$out/$set" >> "$out/action-space.log" 2>&1
done
policies=()
for set in "${sets[@]}"; do
    for k in 0 1; do
        policies+=(--policy "$set-$k=$out/$set/session-$k")
        f=$out/eval/$set-$k.json
        [ -f "$f" ] && continue
        mkdir -p "$out/eval"
        log "eval $set session $k"
        "$bin" eval --policy "$out/$set/session-$k" --push-speed 53 --until-falls 20 --max-steps 1000000 \
            --seed 3 --out "$f.tmp" >> "$out/action-space.log" 2>&1
        mv "$f.tmp" "$f"
    done
done
log "capability maps"
# The walking engine's map at these settings is committed (scripts/capability-map.sh, seed 1).
mkdir -p "$out/capability"
cp -n "$here/docs/experiments/capability/baseline.json" "$out/capability/" || true
"$bin" eval capability --policy baseline "${policies[@]}" --directions 16 --speeds 20:160:10 --trials 24 \
    --seed 1 --out "$out/capability" 2>&1 | tee -a "$out/action-space.log"
cols=()
for set in "${sets[@]}"; do
    cols+=(--policy "$set=$out/eval/$set-0.json" --policy "$set=$out/eval/$set-1.json")
done
"$bin" report --baseline "$here/docs/experiments/models/baseline-53.json" "${cols[@]}" --out "$out/report"
log "done"
