#!/usr/bin/env bash
# The four policies of Table 1 (π_S, π_U, π_TL, π_IL), one session each, trained with the seeds
# and budgets of the committed campaign's best sessions (scripts/campaign.sh: RAS seed 14, RAU
# seed 21, the fine-tune seed 51 from that π_U, π_IL distilled with seed 2). Training is
# deterministic for a seed on one machine, but this build is not the campaign's: the #22 loss
# split reorders float sums (first update's losses agree to ~1e-8) and the episode window's
# order was fixed after the campaign, so these are new sessions at those seeds, not the
# campaign's policies. Their newest checkpoints and configs go to models/<name>/, where
# `pushback eval --policy models/pi_il` loads them. Resumable: finished steps are skipped.
#   bash scripts/final-policies.sh WORK_DIR
set -euo pipefail
work=${1:?usage: final-policies.sh WORK_DIR}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
mkdir -p "$work"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$work/final-policies.log"; }
exp() { # name task steps seed [more args]: one session, seeded as the campaign's session was
    local name=$1 task=$2 steps=$3 seed=$4; shift 4
    log "$name: $task, $steps steps, seed $seed $*"
    "$bin" experiment --task "$task" --repeats 1 --steps "$steps" --seed "$seed" --out "$work/$name" --no-progress "$@" \
        >> "$work/final-policies.log" 2>&1
}
# Campaign: ras ×4 from seed 11, best session 3 (seed 14); rau ×4 from seed 21, best session 0;
# tl ×4 from seed 51 warm-started from rau session k, best session 0; il-triplet seeds 1–2, best
# session 1 (seed 2), distilled from ras session 3 and rau session 0.
exp pi_s ras 1000000 14
exp pi_u rau 1000000 21
exp pi_tl ras 600000 51 --init-from "$work/pi_u"
il=$work/pi_il/session-0
if [ ! -d "$il/checkpoints" ]; then
    log "pi_il: distill triplet, seed 2"
    "$bin" distill --expert "$work/pi_s/session-0=sagittal" --expert "$work/pi_u/session-0=left" --out "$il" \
        --loss triplet --states 50000 --epochs 10 --dagger 1 --seed 2 --no-progress >> "$work/final-policies.log" 2>&1
fi
for name in pi_s pi_u pi_tl pi_il; do
    src=$work/$name/session-0
    dst=$here/models/$name
    manifest=$(ls "$src"/checkpoints/ckpt-*.json | sort | tail -n 1)
    tensors=$(sed -n 's/.*"tensors_file": *"\([^"]*\)".*/\1/p' "$manifest")
    rm -rf "$dst"
    mkdir -p "$dst/checkpoints"
    cp "$src/config.toml" "$dst/"
    cp "$manifest" "$src/checkpoints/$tensors" "$dst/checkpoints/"
    if [ -f "$src/progress.csv" ]; then cp "$src/progress.csv" "$dst/"; fi
    log "$name -> models/$name ($(basename "$manifest"))"
done
