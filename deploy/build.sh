#!/usr/bin/env bash
# One step from source to image: statically linked release binaries (glibc, +crt-static) and a
# FROM-scratch image `${PUSHBACK_IMAGE:-pushback:local}`. Nothing is pulled. Whatever fails, the
# last line on stderr names the step.
set -Eeuo pipefail
cd "$(dirname "$0")/.."
source deploy/checks.sh
step="starting"
trap 'echo "build.sh: the step \"$step\" failed (exit status $?)." >&2' ERR
image=${PUSHBACK_IMAGE:-pushback:local}
target=x86_64-unknown-linux-gnu

step="checking that glibc is at least 2.34"
require_glibc_234
# With an explicit --target, RUSTFLAGS reach only the target's crates, not build scripts or
# proc-macros, which must stay dynamic.
# Two builds, so that neither binary carries what only the other needs: the actor without
# candle (common's `train` feature), the learner's `pushback` without the lab's plotting stack.
step="building the static pushback-actor (cargo build --target $target)"
RUSTFLAGS="-C target-feature=+crt-static" cargo build --release --target "$target" -p pushback-actor --bins
step="building the static pushback without the lab (cargo build --target $target)"
RUSTFLAGS="-C target-feature=+crt-static" cargo build --release --target "$target" \
    -p pushback-cli --no-default-features --bins
step="preparing the build context"
ctx=target/docker-context
rm -rf "$ctx"
mkdir -p "$ctx/runs"
for b in pushback pushback-actor; do
    step="stripping $b"
    cp "target/$target/release/$b" "$ctx/$b"
    strip "$ctx/$b"
    step="checking that $b needs no shared library"
    require_static "$ctx/$b"
done
cp deploy/Dockerfile "$ctx/Dockerfile"
step="building the image $image (docker build)"
docker build --quiet -t "$image" "$ctx" >/dev/null
step="reading the image size"
bytes=$(docker image inspect --format '{{.Size}}' "$image")
mib() { echo "$(($(stat -c %s "$1") / 1024 / 1024)) MiB"; }
echo "built $image: $((bytes / 1024 / 1024)) MiB ($(mib "$ctx/pushback") pushback, $(mib "$ctx/pushback-actor") pushback-actor)"
