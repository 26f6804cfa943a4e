#!/usr/bin/env bash
# The push-strength curriculum study's second arm (issue #25 item 1): RAU on a fixed ramp from
# 53 to 70 m/s (docs/experiments/curriculum/rau-ramp.toml), two sessions (seeds 71, 72) at the
# budget of scripts/curriculum.sh, measured the same way against the committed sessions of that
# script (models/study-curriculum/): the capability map (their kept JSONs are reused from
# docs/experiments/curriculum/capability) and Table 1 at 53 m/s (to 20 falls or 1M steps, seed 3).
# Resumable: the experiment continues, kept results are reused. FROM_MODELS=1 skips training and
# measures the committed ramp sessions (models/study-curriculum/ramp-K) instead.
#   bash scripts/curriculum-ramp.sh OUT_DIR [STEPS, default 1000000]
set -euo pipefail
out=${1:?usage: curriculum-ramp.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
study=$here/models/study-curriculum
mkdir -p "$out/capability" "$out/eval"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/ramp.log"; }
ramp() { if [ -n "${FROM_MODELS:-}" ]; then echo "$study/ramp-$1"; else echo "$out/ramp/session-$1"; fi; }
if [ -z "${FROM_MODELS:-}" ]; then
    log "train ramp"
    "$bin" experiment --task rau --config "$here/docs/experiments/curriculum/rau-ramp.toml" --repeats 2 \
        --steps "$steps" --seed 71 --out "$out/ramp" --no-progress >> "$out/ramp.log" 2>&1
fi
log "capability maps"
cp -n "$here"/docs/experiments/curriculum/capability/*.json "$out/capability/" || true
"$bin" eval capability --policy baseline \
    --policy "curriculum-0=$study/curriculum-0" --policy "curriculum-1=$study/curriculum-1" \
    --policy "ramp-0=$(ramp 0)" --policy "ramp-1=$(ramp 1)" \
    --policy "fixed-0=$study/fixed-0" --policy "fixed-1=$study/fixed-1" \
    --directions 16 --speeds 20:160:10 --trials 24 --seed 1 --out "$out/capability" 2>&1 | tee -a "$out/ramp.log"
cp -n "$here"/docs/experiments/curriculum/eval/*.json "$out/eval/" || true
for name in ramp-0 ramp-1 fixed-1; do
    f=$out/eval/$name-53.json
    [ -f "$f" ] && continue
    case $name in ramp-*) dir=$(ramp "${name#ramp-}") ;; *) dir=$study/$name ;; esac
    log "eval $name at 53 m/s"
    "$bin" eval --policy "$dir" --push-speed 53 --until-falls 20 --max-steps 1000000 --seed 3 \
        --out "$f.tmp" >> "$out/ramp.log" 2>&1
    mv "$f.tmp" "$f"
done
"$bin" report --baseline "$here/docs/experiments/models/baseline-53.json" \
    --policy "curriculum=$out/eval/curriculum-0-53.json" --policy "curriculum=$out/eval/curriculum-1-53.json" \
    --policy "ramp=$out/eval/ramp-0-53.json" --policy "ramp=$out/eval/ramp-1-53.json" \
    --policy "fixed=$out/eval/fixed-0-53.json" --policy "fixed=$out/eval/fixed-1-53.json" --out "$out/report-53"
log "done"
