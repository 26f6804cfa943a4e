#!/usr/bin/env bash
# Table 1 of the committed policies (models/) and the baseline, evaluated until 20 falls or 1M
# steps per task (issue #24), at the training speed and stronger pushes. Seed 3: not the seed
# any policy was chosen on (the campaign picked its best sessions on seed 1). Resumable: an
# existing JSON is kept.
#   bash scripts/eval-models.sh OUT_DIR [SPEEDS, default 53,60,66]
set -euo pipefail
out=${1:?usage: eval-models.sh OUT_DIR [SPEEDS]}
speeds=${2:-53,60,66}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
mkdir -p "$out"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/eval-models.log"; }
for v in ${speeds//,/ }; do
    for p in baseline pi_s pi_u pi_tl pi_il; do
        f=$out/$p-$v.json
        [ -f "$f" ] && continue
        pol=$p; [ "$p" = baseline ] || pol=$here/models/$p
        log "eval $p at $v m/s"
        "$bin" eval --policy "$pol" --push-speed "$v" --until-falls 20 --max-steps 1000000 --seed 3 --out "$f.tmp" \
            >> "$out/eval-models.log" 2>&1
        mv "$f.tmp" "$f"
    done
done
log "done"
