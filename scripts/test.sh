#!/usr/bin/env bash
# The test command (README): build the binaries the integration tests start, then run every
# test in release (multibody physics crawls in debug builds).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins
cargo test --release --workspace
