#!/usr/bin/env bash
# Copy what a campaign produced and docs should keep (tables, curves, eval JSON, training logs)
# into a docs directory; never the checkpoints.
#   bash scripts/collect.sh CAMPAIGN_DIR DOCS_DIR
set -euo pipefail
src=${1:?usage: collect.sh CAMPAIGN_DIR DOCS_DIR}
dst=${2:?usage: collect.sh CAMPAIGN_DIR DOCS_DIR}
mkdir -p "$dst"
shopt -s nullglob
for f in "$src"/baseline.json "$src"/robust-*.json "$src"/inference.txt "$src"/campaign.log; do
    cp "$f" "$dst/"
done
for exp in "$src"/*/; do
    name=$(basename "$exp")
    case $name in report | .best) continue ;; esac
    # Experiments hold session-k/ runs; a distilled policy is one run directory.
    runs=("$exp"session-*/)
    [ ${#runs[@]} -eq 0 ] && runs=("$exp")
    for run in "${runs[@]}"; do
        tag=$name; [ "$run" = "$exp" ] || tag="$name-$(basename "$run")"
        [ -f "$run/eval.json" ] && cp "$run/eval.json" "$dst/$tag-eval.json"
        [ -f "$run/progress.csv" ] && cp "$run/progress.csv" "$dst/$tag-progress.csv"
        [ -f "$run/distill.json" ] && cp "$run/distill.json" "$dst/$tag-distill.json"
    done
done
if [ -d "$src/report" ]; then
    rm -rf "$dst/report"
    cp -r "$src/report" "$dst/report"
fi
echo "collect.sh: copied $(find "$dst" -type f | wc -l) files into $dst"
