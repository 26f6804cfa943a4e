#!/usr/bin/env bash
# The real-NAO profile's policies (issue #25 item 3): π_S, π_U and π_IL trained on the NAO V5
# profile (docs/experiments/nao-v5/nao-v5.toml: NAO V5 masses and motors, pushes at 31 m/s) with
# the seeds and budgets of scripts/final-policies.sh; then Table 1 at 31 m/s (scripts/eval-models-nao-v5.sh: to 20 falls or 1M
# steps, seed 3) and the capability maps (16 directions, 10..100 m/s in steps of 5, 24 trials,
# seed 1) of the engine alone, π_U and π_IL. The newest checkpoints go to models/nao-v5/<name>/.
# Resumable: finished sessions, evaluations and maps are kept.
#   bash scripts/nao-v5.sh OUT_DIR [STEPS, default 1000000]
set -euo pipefail
out=${1:?usage: nao-v5.sh OUT_DIR [STEPS]}
steps=${2:-1000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
cfg=$here/docs/experiments/nao-v5/nao-v5.toml
mkdir -p "$out/eval" "$out/capability"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/nao-v5.log"; }
exp() { # name task seed
    log "train $1: $2, $steps steps, seed $3"
    /usr/bin/time -f "$1: %e s wall" "$bin" experiment --task "$2" --config "$cfg" --repeats 1 --steps "$steps" \
        --seed "$3" --out "$out/$1" --no-progress >> "$out/nao-v5.log" 2>&1
}
exp pi_s ras 14
exp pi_u rau 21
il=$out/pi_il/session-0
if [ ! -d "$il/checkpoints" ]; then
    log "distill pi_il: triplet, seed 2"
    /usr/bin/time -f "pi_il: %e s wall" "$bin" distill --expert "$out/pi_s/session-0=sagittal" \
        --expert "$out/pi_u/session-0=left" --out "$il" --loss triplet --states 50000 --epochs 10 --dagger 1 \
        --seed 2 --no-progress >> "$out/nao-v5.log" 2>&1
fi
for name in pi_s pi_u pi_il; do
    src=$out/$name/session-0
    dst=$here/models/nao-v5/$name
    manifest=$(ls "$src"/checkpoints/ckpt-*.json | sort | tail -n 1)
    tensors=$(sed -n 's/.*"tensors_file": *"\([^"]*\)".*/\1/p' "$manifest")
    rm -rf "$dst"
    mkdir -p "$dst/checkpoints"
    cp "$src/config.toml" "$dst/"
    cp "$manifest" "$src/checkpoints/$tensors" "$dst/checkpoints/"
    if [ -f "$src/progress.csv" ]; then cp "$src/progress.csv" "$dst/"; fi
done
log "policies in models/nao-v5"
# Table 1 of what was just copied to models/nao-v5 (OUT/eval, OUT/report).
PUSHBACK_BIN=$bin bash "$here/scripts/eval-models-nao-v5.sh" "$out"
log "capability maps"
"$bin" eval capability --config "$cfg" --policy baseline --policy "pi_u=$out/pi_u/session-0" \
    --policy "pi_il=$out/pi_il/session-0" --directions 16 --speeds 10:100:5 --trials 24 --seed 1 \
    --out "$out/capability" 2>&1 | tee -a "$out/nao-v5.log"
log "done"
