#!/usr/bin/env bash
# The budget study (issue #25 item 4): RAU (seed 81) and RAS (seed 85), two sessions each, at
# STEPS (default 5,000,000) with every checkpoint kept (docs/experiments/budget/keep.toml).
# Each session's final policy and its checkpoint at version 240 (983,040 steps, where a 1M
# session of the same schedule would still be at 80 % of its learning rate) get Table 1 at
# 53 m/s (to 20 falls or 1M steps, seed 3) and the capability map (16 directions, as
# scripts/capability-map.sh), beside the committed 1M-step policy of the task (pi_u, pi_s; their
# kept results are reused). Resumable: experiments continue, kept results are reused.
# TASKS (default "rau ras") picks the arms, e.g. TASKS=rau for the first session's half.
# FROM_MODELS=1 evaluates the committed models/study-budget/TASK-K-{5m,1m} without training.
#   bash scripts/budget.sh OUT_DIR [STEPS]
set -euo pipefail
out=${1:?usage: budget.sh OUT_DIR [STEPS]}
steps=${2:-5000000}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
read -r -a tasks <<< "${TASKS:-rau ras}"
mkdir -p "$out/eval" "$out/capability"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/budget.log"; }
seed_of() { case $1 in rau) echo 81 ;; ras) echo 85 ;; *) echo "unknown task $1" >&2; exit 2 ;; esac; }
# The committed 1M-step policy of the same task (models/), the reference column.
ref_of() { case $1 in rau) echo pi_u ;; ras) echo pi_s ;; esac; }
# A run directory holding one checkpoint of SESSION (eval acts with a directory's newest).
snapshot() { # session_dir version dest
    local ck
    ck=$(printf 'ckpt-%010d' "$2")
    [ -f "$1/checkpoints/$ck.safetensors" ] || { echo "no checkpoint $ck in $1" >&2; exit 2; }
    mkdir -p "$3/checkpoints"
    cp "$1/config.toml" "$3/"
    cp "$1/checkpoints/$ck".* "$3/checkpoints/"
}
evaluate() { # name dir
    local f=$out/eval/$1.json
    [ -f "$f" ] && return 0
    log "eval $1 at 53 m/s"
    "$bin" eval --policy "$2" --push-speed 53 --until-falls 20 --max-steps 1000000 --seed 3 \
        --out "$f.tmp" >> "$out/budget.log" 2>&1
    mv "$f.tmp" "$f"
}
policies=()
cols=()
for task in "${tasks[@]}"; do
    if [ "${FROM_MODELS:-0}" != 1 ]; then
        log "train $task, $steps steps"
        "$bin" experiment --task "$task" --config "$here/docs/experiments/budget/keep.toml" --repeats 2 \
            --steps "$steps" --seed "$(seed_of "$task")" --out "$out/$task" --no-progress >> "$out/budget.log" 2>&1
    fi
    for k in 0 1; do
        if [ "${FROM_MODELS:-0}" = 1 ]; then
            s=$here/models/study-budget/$task-$k-5m
            one=$here/models/study-budget/$task-$k-1m
        else
            s=$out/$task/session-$k
            one=$out/snap/$task-$k-1m
            [ -d "$one" ] || snapshot "$s" 240 "$one"
        fi
        evaluate "$task-$k-5m" "$s"
        evaluate "$task-$k-1m" "$one"
        policies+=(--policy "$task-$k-5m=$s" --policy "$task-$k-1m=$one")
        cols+=(--policy "$task-5m=$out/eval/$task-$k-5m.json" --policy "$task-1m=$out/eval/$task-$k-1m.json")
    done
    ref=$(ref_of "$task")
    cols+=(--policy "$ref=$here/docs/experiments/models-v3/$ref-53.json")
    policies+=(--policy "$ref=$here/models/$ref")
    cp -n "$here/docs/experiments/capability/$ref.json" "$out/capability/" || true
done
"$bin" report --baseline "$here/docs/experiments/models-v3/baseline-53.json" "${cols[@]}" --out "$out/report"
log "capability maps"
cp -n "$here/docs/experiments/capability/baseline.json" "$out/capability/" || true
"$bin" eval capability --policy baseline "${policies[@]}" --directions 16 --speeds 20:160:10 --trials 24 \
    --seed 1 --out "$out/capability" 2>&1 | tee -a "$out/budget.log"
log "done"
