#!/usr/bin/env bash
# The push-strength curriculum study's fixed-schedule arms (issue #25 item 1): RAU on a ramp,
# ARM=ramp (default; 53 -> 70 m/s, docs/experiments/curriculum/rau-ramp.toml) or ARM=ramp100
# (53 -> 100 m/s, rau-ramp100.toml), two sessions (seeds 71, 72) at the budget of
# scripts/curriculum.sh, measured the same way against the committed sessions of that script
# (models/study-curriculum/): the capability map (their kept JSONs are reused from
# docs/experiments/curriculum/capability) and Table 1 at 53 m/s (to 20 falls or 1M steps, seed 3).
# Resumable: the experiment continues, kept results are reused. FROM_MODELS=1 skips training and
# measures the committed sessions of the arm (models/study-curriculum/ARM-K) instead.
#   [ARM=ramp100] bash scripts/curriculum-ramp.sh OUT_DIR [STEPS, default 1000000]
set -euo pipefail
out=${1:?usage: curriculum-ramp.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
study=$here/models/study-curriculum
arm=${ARM:-ramp}
case $arm in ramp | ramp100) ;; *) echo "ARM must be ramp or ramp100, not $arm" >&2; exit 2 ;; esac
mkdir -p "$out/capability" "$out/eval"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/$arm.log"; }
session() { if [ -n "${FROM_MODELS:-}" ]; then echo "$study/$arm-$1"; else echo "$out/$arm/session-$1"; fi; }
if [ -z "${FROM_MODELS:-}" ]; then
    log "train $arm"
    "$bin" experiment --task rau --config "$here/docs/experiments/curriculum/rau-$arm.toml" --repeats 2 \
        --steps "$steps" --seed 71 --out "$out/$arm" --no-progress >> "$out/$arm.log" 2>&1
fi
log "capability maps"
cp -n "$here"/docs/experiments/curriculum/capability/*.json "$out/capability/" || true
"$bin" eval capability --policy baseline \
    --policy "curriculum-0=$study/curriculum-0" --policy "curriculum-1=$study/curriculum-1" \
    --policy "$arm-0=$(session 0)" --policy "$arm-1=$(session 1)" \
    --policy "fixed-0=$study/fixed-0" --policy "fixed-1=$study/fixed-1" \
    --directions 16 --speeds 20:160:10 --trials 24 --seed 1 --out "$out/capability" 2>&1 | tee -a "$out/$arm.log"
cp -n "$here"/docs/experiments/curriculum/eval/*.json "$out/eval/" || true
for name in "$arm-0" "$arm-1" fixed-1; do
    f=$out/eval/$name-53.json
    [ -f "$f" ] && continue
    case $name in fixed-*) dir=$study/$name ;; *) dir=$(session "${name##*-}") ;; esac
    log "eval $name at 53 m/s"
    "$bin" eval --policy "$dir" --push-speed 53 --until-falls 20 --max-steps 1000000 --seed 3 \
        --out "$f.tmp" >> "$out/$arm.log" 2>&1
    mv "$f.tmp" "$f"
done
"$bin" report --baseline "$here/docs/experiments/models-v3/baseline-53.json" \
    --policy "curriculum=$out/eval/curriculum-0-53.json" --policy "curriculum=$out/eval/curriculum-1-53.json" \
    --policy "$arm=$out/eval/$arm-0-53.json" --policy "$arm=$out/eval/$arm-1-53.json" \
    --policy "fixed=$out/eval/fixed-0-53.json" --policy "fixed=$out/eval/fixed-1-53.json" --out "$out/report-53"
log "done"
