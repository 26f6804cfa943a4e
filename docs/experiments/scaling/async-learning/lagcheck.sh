#!/bin/bash
# The async learning checks of docs/experiments/scaling/journal.md ("23 December, late" and "24 December"): runs one
# after the other (resumable: a finished run is skipped), the actor processes reniced to 10 as
# they start. A spec is "CONFIG ACTORS ENVS_PER_ACTOR SEED", CONFIG a .toml of this directory;
# SPECS (one per line) replaces the default list.
cd "$(dirname "$0")/../../../.."
D=docs/experiments/scaling/async-learning
export PUSHBACK_ACTOR_BIN=${PUSHBACK_ACTOR_BIN:-target/release/pushback-actor}; PUSHBACK=${PUSHBACK:-target/release/pushback}; RUNS=${RUNS:-runs}
SPECS=${SPECS:-"async-lag6 6 64 11
async-lag12 12 64 11
async-lag6 6 64 12
async-lag12 12 64 12
async-lag6 6 64 13
async-lag12 12 64 13"}
mkdir -p "$RUNS"
while read -r C A E S; do
  [ -n "$C" ] || continue
  R=$RUNS/$C-seed$S
  [ -f $R/done ] && continue
  rm -rf $R
  echo "$(date -u +%H:%M:%S) start $C actors $A x $E seed $S" >> $RUNS/lagcheck.log
  "$PUSHBACK" local --config $D/$C.toml --actors $A --envs-per-actor $E --seed $S --steps 1000000 --run $R --no-progress > $R.out 2>&1 &
  P=$!
  while kill -0 $P 2>/dev/null; do for a in $(pgrep -f "pushback-actor.*--parent-pid $P"); do renice -n 10 -p $a >/dev/null 2>&1; done; sleep 3; done
  wait $P && touch $R/done
  echo "$(date -u +%H:%M:%S) end $C seed $S" >> $RUNS/lagcheck.log
done <<< "$SPECS"
