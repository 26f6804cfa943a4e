#!/usr/bin/env bash
# Table 1 from the evaluation JSON committed under docs/experiments/campaign (one file per
# session), with the report's current estimators: no retraining, no re-evaluation.
#   bash scripts/table1-committed.sh [OUT_DIR]   (default docs/experiments/campaign/report-v2)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${PUSHBACK_BIN:-$here/target/release/pushback}
c=$here/docs/experiments/campaign
out=${1:-$c/report-v2}
args=()
col() { # name file-prefix
    local f
    for f in "$c/$2"-session-*-eval.json; do args+=(--policy "$1=$f"); done
}
col π_S ras; col π_U rau; col π_TL tl; col π_IL il-triplet; col π_IL-mse il-mse; col RANP ranp
"$bin" report --baseline "$c/baseline.json" "${args[@]}" --out "$out"
