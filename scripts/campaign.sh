#!/usr/bin/env bash
# The reproduction campaign of EXPERIMENTS.md, resumable: rerun it and finished steps are
# skipped (experiments skip finished sessions, evals skip existing eval.json files).
#   bash scripts/campaign.sh OUT_DIR [CONFIG.toml]
# CONFIG (optional) is layered over every training preset (e.g. the A/B's norm_reward).
# Budgets and seeds are the ones EXPERIMENTS.md reports; change them there and here together.
set -euo pipefail
out=${1:?usage: campaign.sh OUT_DIR [CONFIG.toml]}
extra=${2:-}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
mkdir -p "$out"
cfg=(); [ -n "$extra" ] && cfg=(--config "$extra")
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$out/campaign.log"; }

walk_budget=1000000      # RAS, RAU, RANP: RAS reaches the training window's bound by ~1M (EXPERIMENTS.md A/B);
                         # 5M does not raise RAU's capability map and cost RAS its T_L (EXPERIMENTS.md, budget study)
stand_budget=2000000     # JPL, WSC: both reach the training window's bound by 1.2–1.6M (EXPERIMENTS.md)
finetune=600000          # π_TL: RAU 1M then RAS 0.6M, the paper's 5 : 3
eval_steps=60000         # per task per session (a policy that never falls: bound 20,000)
robust_steps=40000       # per ball speed, on T_U (every direction)
speeds=40,46,53,60,66

exp() { # task repeats steps seed dir [more args]
    local task=$1 r=$2 steps=$3 seed=$4 dir=$5; shift 5
    log "experiment $task x$r, $steps steps, seed $seed -> $dir $*"
    "$bin" experiment --task "$task" --repeats "$r" --steps "$steps" --seed "$seed" --out "$dir" --no-progress "${cfg[@]}" "$@" >> "$out/campaign.log" 2>&1
}
evaluate() { # run_dir
    local d=$1
    [ -f "$d/eval.json" ] && return 0
    log "eval $d"
    "$bin" eval --policy "$d" --steps "$eval_steps" --seed 1 --out "$d/eval.json" >> "$out/campaign.log" 2>&1
}

[ -f "$out/baseline.json" ] || { log "eval baseline"; "$bin" eval --policy baseline --steps 200000 --seed 1 --out "$out/baseline.json" >> "$out/campaign.log" 2>&1; }
# First what Table 1 and the acceptance need (π_S, π_U, π_TL, π_IL), then the curve-only tasks.
exp ras 4 $walk_budget 11 "$out/ras"
exp rau 4 $walk_budget 21 "$out/rau"
exp ras 4 $finetune 51 "$out/tl" --init-from "$out/rau"   # session k warm-starts from π_U session k
for s in "$out"/tl/session-* "$out"/ras/session-* "$out"/rau/session-*; do evaluate "$s"; done
# π_IL from the best π_S and π_U sessions (the report's rule), triplet and MSE, two seeds each.
best() { # the best session of an experiment, by the report's rule (whole outputs read, no early-closing pipes)
    "$bin" report --policy x="$1" --out "$out/.best" > /dev/null
    local all; all=$(sed -n 's/.*"best_session": "\([^"]*\)".*/\1/p' "$out/.best/table1.json")
    echo "${all%%$'\n'*}"
}
bs=$(best "$out/ras"); bu=$(best "$out/rau"); bt=$(best "$out/tl")
for loss in triplet mse; do
    for k in 0 1; do
        d="$out/il-$loss/session-$k"
        [ -d "$d/checkpoints" ] || { log "distill $loss seed $((k + 1)) from ras/$bs, rau/$bu"; "$bin" distill --expert "$out/ras/$bs=sagittal" --expert "$out/rau/$bu=left" --out "$d" --loss $loss --states 50000 --epochs 10 --dagger 1 --seed $((k + 1)) --no-progress >> "$out/campaign.log" 2>&1; }
        evaluate "$d"
    done
done
bi=$(best "$out/il-triplet")
for p in baseline "ras/$bs" "rau/$bu" "tl/$bt" "il-triplet/$bi"; do
    f="$out/robust-$(echo "$p" | tr / -).json"
    [ -f "$f" ] && continue
    log "robustness $p"
    pol=$p; [ "$p" = baseline ] || pol="$out/$p"
    "$bin" eval --policy "$pol" --task uniform --steps $robust_steps --push-speeds $speeds --seed 2 --out "$f" >> "$out/campaign.log" 2>&1
done
exp ranp 2 $walk_budget 11 "$out/ranp"
for s in "$out"/ranp/session-*; do evaluate "$s"; done
exp jpl 2 $stand_budget 31 "$out/jpl"
exp wsc 2 $stand_budget 41 "$out/wsc"
# Forgetting: fine-tunes of RAU session 0 at 5 : 1 and 5 : 5 beside the 5 : 3 above.
exp ras 1 200000 61 "$out/tl-5to1" --init-from "$out/rau/session-0"
exp ras 1 1000000 61 "$out/tl-5to5" --init-from "$out/rau/session-0"
for s in "$out"/tl-5to1/session-* "$out"/tl-5to5/session-*; do evaluate "$s"; done
log "report"
"$bin" report "$out/ras" "$out/rau" "$out/ranp" "$out/jpl" "$out/wsc" "$out/tl" --baseline "$out/baseline.json" \
    --policy π_S="$out/ras" --policy π_U="$out/rau" --policy π_TL="$out/tl" --policy π_IL="$out/il-triplet" \
    --policy π_IL-mse="$out/il-mse" --policy RANP="$out/ranp" --policy "π_TL 5:1=$out/tl-5to1" --policy "π_TL 5:5=$out/tl-5to5" \
    --robustness baseline="$out/robust-baseline.json" --robustness π_S="$out/robust-ras-$bs.json" \
    --robustness π_U="$out/robust-rau-$bu.json" --robustness π_TL="$out/robust-tl-$bt.json" \
    --robustness π_IL="$out/robust-il-triplet-$bi.json" --out "$out/report" >> "$out/campaign.log" 2>&1
log "inference timing of π_S ras/$bs"
"$bin" bench inference --policy "$out/ras/$bs" | tee "$out/inference.txt" >> "$out/campaign.log"
log "done"
