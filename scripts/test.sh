#!/usr/bin/env bash
# The test command (README): build the binaries the integration tests start, then run every
# test in release (multibody physics crawls in debug builds), then the heavy fault tests and the
# compose cluster one at a time (they load both cores; the compose test builds the image and is
# skipped with a reason where no Docker engine is reachable, unless PUSHBACK_REQUIRE_DOCKER=1),
# then the Python Monitor client against a real learner (skipped, saying so, without python3).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins
cargo test --release --workspace
cargo test --release --workspace --test integration -- --ignored --test-threads=1 --nocapture
bash scripts/python-client.sh
