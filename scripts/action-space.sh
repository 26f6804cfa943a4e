#!/usr/bin/env bash
# The action-space study (issue #25 item 2): RAU at an equal budget with the policy moving
# the ankles only, the hips only, RAS's 10 hip/ankle residuals, or all 12 leg joints
# (docs/experiments/action-space/*.toml); two sessions each (seeds 61, 62), then each
# session's capability map (16 directions, as scripts/capability-map.sh) and Table 1 at 53 m/s
# to 20 falls or 1M steps. Resumable: experiments continue, kept results are reused.
# FROM_MODELS=1 skips training and measures the committed sessions (models/study-action-space/).
#   [FROM_MODELS=1] bash scripts/action-space.sh OUT_DIR [STEPS, default 1000000]
set -euo pipefail
out=${1:?usage: action-space.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
sets=(ankle hips hip legs)
mkdir -p "$out"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/action-space.log"; }
session() { if [ -n "${FROM_MODELS:-}" ]; then echo "$here/models/study-action-space/$1-$2"; else echo "$out/$1/session-$2"; fi; }
for set in "${sets[@]}"; do
    [ -n "${FROM_MODELS:-}" ] && break
    log "train $set"
    "$bin" experiment --task rau --config "$here/docs/experiments/action-space/$set.toml" --repeats 2 \
        --steps "$steps" --seed 61 --out "$out/$set" >> "$out/action-space.log" 2>&1
done
policies=()
for set in "${sets[@]}"; do
    for k in 0 1; do
        policies+=(--policy "$set-$k=$(session "$set" "$k")")
        f=$out/eval/$set-$k.json
        [ -f "$f" ] && continue
        mkdir -p "$out/eval"
        log "eval $set session $k"
        "$bin" eval --policy "$(session "$set" "$k")" --push-speed 53 --until-falls 20 --max-steps 1000000 \
            --seed 3 --out "$f.tmp" >> "$out/action-space.log" 2>&1
        mv "$f.tmp" "$f"
    done
done
log "capability maps"
# The walking engine's map at these settings under v3 is committed beside the study's (seed 1).
mkdir -p "$out/capability"
cp -n "$here/docs/experiments/action-space/capability/baseline.json" "$out/capability/" || true
cap=(--directions 16 --speeds 20:160:10 --trials 24 --seed 1)
"$bin" eval capability "${policies[@]}" --policy baseline "${cap[@]}" --out "$out/capability" 2>&1 | tee -a "$out/action-space.log"
# One figure per session (four arms and the engine; nine lines share too few colours): the
# maps are kept, so this only draws.
for k in 0 1; do
    mkdir -p "$out/session-$k"
    sel=()
    for set in "${sets[@]}"; do
        cp -n "$out/capability/$set-$k.json" "$out/session-$k/"
        sel+=(--policy "$set-$k=$(session "$set" "$k")")
    done
    cp -n "$out/capability/baseline.json" "$out/session-$k/"
    "$bin" eval capability "${sel[@]}" --policy baseline "${cap[@]}" --out "$out/session-$k" >> "$out/action-space.log" 2>&1
done
cols=()
for set in "${sets[@]}"; do
    cols+=(--policy "$set=$out/eval/$set-0.json" --policy "$set=$out/eval/$set-1.json")
done
"$bin" report --baseline "$here/docs/experiments/models-v3/baseline-53.json" "${cols[@]}" --out "$out/report"
log "done"
