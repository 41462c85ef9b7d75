#!/usr/bin/env bash
# Build deploy/quickstart/check, which decodes a kind cluster config strictly into kind's own Go
# types, into ${CNMPC_FLEET_CACHE:-$HOME/.cache/cnmpc-fleet}/quickstart/kind-check-<hash of its
# sources> (a setup step: `make build-quickstart-check`, part of `make build`; kind's module
# comes from the Go module proxy). Prints the binary's path. With --check it builds nothing:
# it prints the path, or one line saying how to build it (exit 1).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cache="${CNMPC_FLEET_CACHE:-$HOME/.cache/cnmpc-fleet}/quickstart"
key="$(cat "$here/check/go.mod" "$here/check/go.sum" "$here/check/main.go" | sha256sum | cut -c1-16)"
out="$cache/kind-check-$key"
if [[ "${1:-}" == "--check" ]]; then
    if [[ -x "$out" ]]; then
        echo "$out"
        exit 0
    fi
    echo "the kind config checker is not built: run \`make build-quickstart-check\`" >&2
    exit 1
fi
mkdir -p "$cache"
exec 9>"$cache/.lock"
flock 9
if [[ ! -x "$out" ]]; then
    echo "[quickstart] building the kind config checker into $out" >&2
    (cd "$here/check" && go build -o "$out.tmp" .)
    mv "$out.tmp" "$out"
fi
echo "$out"
