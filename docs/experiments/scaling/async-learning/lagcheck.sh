#!/bin/bash
# The lag 6 / 12 learning check of docs/scaling.md ("23 December, late"): runs one after the
# other (resumable: a finished run is skipped), the actor processes reniced to 10 as they start.
cd "$(dirname "$0")/../../../.."
D=docs/experiments/scaling/async-learning
export PUSHBACK_ACTOR_BIN=${PUSHBACK_ACTOR_BIN:-target/release/pushback-actor}; PUSHBACK=${PUSHBACK:-target/release/pushback}; RUNS=${RUNS:-runs}
mkdir -p "$RUNS"
for spec in "6 6 64 11" "12 12 64 11" "6 6 64 12" "12 12 64 12" "6 6 64 13" "12 12 64 13"; do
  set -- $spec; L=$1; A=$2; E=$3; S=$4
  R=$RUNS/async-lag$L-seed$S
  [ -f $R/done ] && continue
  rm -rf $R
  echo "$(date -u +%H:%M:%S) start lag $L actors $A x $E seed $S" >> $RUNS/lagcheck.log
  "$PUSHBACK" local --config $D/async-lag$L.toml --actors $A --envs-per-actor $E --seed $S --steps 1000000 --run $R --no-progress > $R.out 2>&1 &
  P=$!
  while kill -0 $P 2>/dev/null; do for a in $(pgrep -f "pushback-actor.*--parent-pid $P"); do renice -n 10 -p $a >/dev/null 2>&1; done; sleep 3; done
  wait $P && touch $R/done
  echo "$(date -u +%H:%M:%S) end lag $L seed $S" >> $RUNS/lagcheck.log
done
