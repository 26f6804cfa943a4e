#!/usr/bin/env bash
# One step from source to image: statically linked release binaries (glibc, +crt-static) and a
# FROM-scratch image `${PUSHBACK_IMAGE:-pushback:local}`. Nothing is pulled.
set -euo pipefail
cd "$(dirname "$0")/.."
image=${PUSHBACK_IMAGE:-pushback:local}
target=x86_64-unknown-linux-gnu
# A static glibc resolves host names (actors find `learner`) without NSS modules only from 2.34
# on; older ones would need libnss_dns.so at run time, which a scratch image does not have.
glibc=$(ldd --version | head -n1 | grep -oE '[0-9]+\.[0-9]+$')
if [ "$(printf '%s\n2.34\n' "$glibc" | sort -V | head -n1)" != "2.34" ]; then
    echo "build.sh: glibc $glibc is older than 2.34; a static build could not resolve names" >&2
    exit 1
fi
# With an explicit --target, RUSTFLAGS reach only the target's crates, not build scripts or
# proc-macros, which must stay dynamic.
RUSTFLAGS="-C target-feature=+crt-static" cargo build --release --target "$target" \
    -p pushback-learner -p pushback-actor --bins
ctx=target/docker-context
rm -rf "$ctx"
mkdir -p "$ctx/runs"
for b in pushback pushback-actor; do
    cp "target/$target/release/$b" "$ctx/$b"
    strip "$ctx/$b"
    if readelf -d "$ctx/$b" | grep -q NEEDED; then
        echo "build.sh: $b needs shared libraries; it cannot run FROM scratch" >&2
        exit 1
    fi
done
cp deploy/Dockerfile "$ctx/Dockerfile"
docker build --quiet -t "$image" "$ctx" >/dev/null
bytes=$(docker image inspect --format '{{.Size}}' "$image")
echo "built $image: $((bytes / 1024 / 1024)) MiB ($(du -h "$ctx/pushback" | cut -f1) pushback, $(du -h "$ctx/pushback-actor" | cut -f1) pushback-actor)"
