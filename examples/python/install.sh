#!/usr/bin/env bash
# Make examples/python/.venv with the client's dependencies and generate the gRPC stubs from
# proto/ into examples/python/gen (both git-ignored). Rerun after a proto change.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
python=${PYTHON:-python3}
"$python" -m venv "$here/.venv"
"$here/.venv/bin/pip" install --quiet --disable-pip-version-check -r "$here/requirements.txt"
rm -rf "$here/gen"
mkdir -p "$here/gen"
"$here/.venv/bin/python" -m grpc_tools.protoc -I "$root/proto" \
    --python_out="$here/gen" --grpc_python_out="$here/gen" "$root/proto/pushback/v1/pushback.proto"
echo "install.sh: stubs in $here/gen, run: $here/.venv/bin/python $here/watch.py --learner HOST:PORT"
