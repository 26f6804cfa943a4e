#!/usr/bin/env bash
# The push-recovery capability map (issue #24 item 6) of the walking engine alone and the
# committed final policies (models/): 16 directions, ball speeds 20..160 m/s in steps of 10,
# 24 single-push trials per cell, seed 1. Resumable: a policy whose JSON is in OUT_DIR with the
# same settings is kept.
#   bash scripts/capability-map.sh OUT_DIR [SEED, default 1]
set -euo pipefail
out=${1:?usage: capability-map.sh OUT_DIR [SEED]}
seed=${2:-1}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
mkdir -p "$out"
echo "[$(date -u +%H:%M:%S)] capability map, seed $seed" | tee -a "$out/capability.log"
/usr/bin/time -v "$bin" eval capability \
    --policy baseline --policy "$here/models/pi_s" --policy "$here/models/pi_u" \
    --policy "$here/models/pi_tl" --policy "$here/models/pi_il" \
    --directions 16 --speeds 20:160:10 --trials 24 --seed "$seed" --out "$out" 2>&1 | tee -a "$out/capability.log"
echo "[$(date -u +%H:%M:%S)] done" | tee -a "$out/capability.log"
