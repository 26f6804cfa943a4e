#!/usr/bin/env bash
# CI check of examples/python: install the client from the package index into a venv, then run
# it against a real learner and actor (cart-pole): it must print rising updates, exit 2 with a
# sentence where no learner listens, and exit 1 on a refused token. Skips, saying so, without
# python3. Needs the release binaries (scripts/test.sh builds them).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v python3 > /dev/null; then
    echo "python-client.sh: skipped, python3 is not installed on this machine"
    exit 0
fi
bin=target/release
tmp=$(mktemp -d)
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2> /dev/null || true; done; wait 2> /dev/null || true; rm -rf "$tmp"; }
trap cleanup EXIT
fail() { echo "python-client.sh: $*" >&2; exit 1; }

bash examples/python/install.sh
py=examples/python/.venv/bin/python
watch() { "$py" examples/python/watch.py "$@"; }
free_port() { "$py" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

# Nothing listens: exit 2 and one sentence.
port=$(free_port)
set +e
out=$(watch --learner "127.0.0.1:$port" --connect-timeout 2 2>&1); rc=$?
set -e
[ $rc -eq 2 ] || fail "no learner: expected exit 2, got $rc: $out"
case $out in *"no learner answered"*) ;; *) fail "no learner: unexpected message: $out" ;; esac

# A real learner with a token and one actor.
printf 'python-client-check-token-0123456789\n' > "$tmp/token"
port=$(free_port)
"$bin/pushback" learner --task cartpole --steps 400000 --run "$tmp/run" --listen "127.0.0.1:$port" \
    --token-file "$tmp/token" > "$tmp/learner.log" 2>&1 &
pids+=($!)
"$bin/pushback-actor" --learner "http://127.0.0.1:$port" --token-file "$tmp/token" > "$tmp/actor.log" 2>&1 &
pids+=($!)

# Without the token: refused, exit 1.
set +e
out=$(watch --learner "127.0.0.1:$port" --connect-timeout 20 2>&1); rc=$?
set -e
[ $rc -eq 1 ] || fail "no token: expected exit 1, got $rc: $out"
case $out in *UNAUTHENTICATED*) ;; *) fail "no token: unexpected message: $out" ;; esac

# With it: three updates whose timesteps rise, also written as CSV.
watch --learner "http://127.0.0.1:$port" --token-file "$tmp/token" --updates 3 --csv "$tmp/watch.csv" | tee "$tmp/watch.out"
rows=$(($(wc -l < "$tmp/watch.csv") - 1))
[ "$rows" -eq 3 ] || fail "expected 3 CSV rows, got $rows"
"$py" - "$tmp/watch.csv" << 'EOF'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
steps = [int(r["timesteps"]) for r in rows]
iters = [int(r["iteration"]) for r in rows]
assert steps == sorted(steps) and len(set(steps)) == len(steps) and steps[0] > 0, f"timesteps do not rise: {steps}"
assert iters == list(range(iters[0], iters[0] + len(iters))), f"iterations skip: {iters}"
print(f"python-client.sh: updates {iters}, timesteps {steps}: ok")
EOF
