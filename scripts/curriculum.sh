#!/usr/bin/env bash
# The push-strength curriculum A/B (issue #25 item 1): RAU with the curriculum
# (docs/experiments/curriculum/rau-curriculum.toml) against RAU at a fixed 53 m/s, at an equal
# budget, two sessions each (seeds 71, 72); then the capability maps (as scripts/capability-map.sh)
# and Table 1 of every session at 53, 66 and 60 m/s (to 20 falls or 1M steps, seed 3).
# Resumable: experiments continue, kept results are reused. FROM_MODELS=1 skips training and
# evaluates the committed sessions in models/study-curriculum/ instead.
#   bash scripts/curriculum.sh OUT_DIR [STEPS, default 1000000]
set -euo pipefail
out=${1:?usage: curriculum.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
mkdir -p "$out"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/curriculum.log"; }
session() { if [ -n "${FROM_MODELS:-}" ]; then echo "$here/models/study-curriculum/$1-$2"; else echo "$out/$1/session-$2"; fi; }
if [ -z "${FROM_MODELS:-}" ]; then
    log "train curriculum"
    "$bin" experiment --task rau --config "$here/docs/experiments/curriculum/rau-curriculum.toml" --repeats 2 \
        --steps "$steps" --seed 71 --out "$out/curriculum" >> "$out/curriculum.log" 2>&1
    log "train fixed"
    "$bin" experiment --task rau --repeats 2 --steps "$steps" --seed 71 --out "$out/fixed" >> "$out/curriculum.log" 2>&1
fi
policies=()
for arm in curriculum fixed; do
    for k in 0 1; do policies+=(--policy "$arm-$k=$(session $arm $k)"); done
done
# The maps first (the study's main measure), then Table 1 at 53 m/s (no loss there), 66 and 60.
log "capability maps"
mkdir -p "$out/capability" "$out/eval"
cp -n "$here/docs/experiments/capability/baseline.json" "$out/capability/" || true
"$bin" eval capability --policy baseline "${policies[@]}" --directions 16 --speeds 20:160:10 --trials 24 \
    --seed 1 --out "$out/capability" 2>&1 | tee -a "$out/curriculum.log"
for v in 53 66 60; do
    for arm in curriculum fixed; do
        for k in 0 1; do
            f=$out/eval/$arm-$k-$v.json
            [ -f "$f" ] && continue
            log "eval $arm session $k at $v m/s"
            "$bin" eval --policy "$(session $arm $k)" --push-speed "$v" --until-falls 20 --max-steps 1000000 \
                --seed 3 --out "$f.tmp" >> "$out/curriculum.log" 2>&1
            mv "$f.tmp" "$f"
        done
    done
done
for v in 53 60 66; do
    "$bin" report --baseline "$here/docs/experiments/models/baseline-$v.json" \
        --policy "curriculum=$out/eval/curriculum-0-$v.json" --policy "curriculum=$out/eval/curriculum-1-$v.json" \
        --policy "fixed=$out/eval/fixed-0-$v.json" --policy "fixed=$out/eval/fixed-1-$v.json" --out "$out/report-$v"
done
log "done"
