#!/usr/bin/env bash
# Build the local cluster's binaries (etcd, kube-apiserver,
# kube-controller-manager, kube-scheduler, kubectl, kwok, helm, and the real
# node's kubelet and pod sandbox program) from Go modules into
# ${CNMPC_FLEET_CACHE:-$HOME/.cache/cnmpc-fleet}/k8s/<version>/bin.
#
# Idempotent: a binary that is already present and answers its version flag
# is skipped. Only the module proxy is used (no Docker, no release downloads).
# Prints the bin dir as the last line of output. Runs under a lock in the
# cache dir, so concurrent builds wait for each other instead of colliding.
#
#   build.sh           build what is missing (progress lines on stderr)
#   build.sh --check   build nothing; exit 3 naming what is missing
set -euo pipefail

K8S_VERSION="v1.35.4"
KWOK_VERSION="v0.8.0"
HELM_VERSION="v4.3.2"

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
CACHE_ROOT="${CNMPC_FLEET_CACHE:-$HOME/.cache/cnmpc-fleet}"
BIN_DIR="${CACHE_ROOT}/k8s/${K8S_VERSION}/bin"

export GOTOOLCHAIN=local
export GOFLAGS="-mod=mod -buildvcs=false"
export CGO_ENABLED=0

if ! command -v go >/dev/null 2>&1; then
    export PATH="/usr/local/go/bin:${PATH}"
fi

BINARIES=(etcd kube-apiserver kube-controller-manager kube-scheduler kubectl kwok helm kubelet pause)
TOTAL=${#BINARIES[@]}
START_SECONDS=${SECONDS}

log() {
    printf '[k8s-build] %s (elapsed %ss)\n' "$*" "$((SECONDS - START_SECONDS))" >&2
}

# Prints the ldflags that stamp the Kubernetes version the way upstream's
# hack/lib/version.sh does, so the binaries do not report v0.0.0-master.
k8s_ldflags() {
    local minor major flags="-s -w" pkg
    major="${K8S_VERSION#v}"
    major="${major%%.*}"
    minor="${K8S_VERSION#v*.}"
    minor="${minor%%.*}"
    for pkg in k8s.io/component-base/version k8s.io/client-go/pkg/version; do
        flags+=" -X ${pkg}.gitVersion=${K8S_VERSION}"
        flags+=" -X ${pkg}.gitMajor=${major}"
        flags+=" -X ${pkg}.gitMinor=${minor}"
        flags+=" -X ${pkg}.gitTreeState=clean"
    done
    printf '%s' "${flags}"
}

# Succeeds when the binary exists and answers its version command.
is_runnable() {
    local name="$1" path="${BIN_DIR}/$1"
    [[ -x "${path}" ]] || return 1
    case "${name}" in
        kubectl) "${path}" version --client >/dev/null 2>&1 ;;
        helm) "${path}" version >/dev/null 2>&1 ;;
        # The sandbox program has no version flag (it would sleep); a static ELF is enough.
        pause) head -c 4 "${path}" | grep -q ELF ;;
        *) "${path}" --version >/dev/null 2>&1 ;;
    esac
}

# Builds to a temporary name first so an interrupted build never leaves a
# half-written binary that a later run would mistake for a good one.
build_one() {
    local name="$1" tmp="${BIN_DIR}/.${1}.tmp"
    case "${name}" in
        etcd)
            (cd "${HERE}/etcd" && go build -p 2 -trimpath -ldflags "-s -w" -o "${tmp}" .)
            ;;
        kubectl | kubelet | kube-*)
            (cd "${HERE}/k8s" && go build -p 2 -trimpath -ldflags "$(k8s_ldflags)" \
                -o "${tmp}" "k8s.io/kubernetes/cmd/${name}")
            ;;
        pause)
            (cd "${HERE}/pause" && go build -trimpath -ldflags "-s -w" -o "${tmp}" .)
            ;;
        kwok)
            GOBIN="${BIN_DIR}/.gobin" go install -p 2 -trimpath -ldflags "-s -w" \
                "sigs.k8s.io/kwok/cmd/kwok@${KWOK_VERSION}"
            mv "${BIN_DIR}/.gobin/kwok" "${tmp}"
            ;;
        helm)
            GOBIN="${BIN_DIR}/.gobin" go install -p 2 -trimpath \
                -ldflags "-s -w -X helm.sh/helm/v4/internal/version.version=${HELM_VERSION} -X helm.sh/helm/v4/internal/version.gitTreeState=clean" \
                "helm.sh/helm/v4/cmd/helm@${HELM_VERSION}"
            mv "${BIN_DIR}/.gobin/helm" "${tmp}"
            ;;
        *)
            echo "unknown binary ${name}" >&2
            return 1
            ;;
    esac
    mv "${tmp}" "${BIN_DIR}/${name}"
}

check() {
    local name missing=()
    for name in "${BINARIES[@]}"; do
        is_runnable "${name}" || missing+=("${name}")
    done
    if ((${#missing[@]})); then
        echo "missing in ${BIN_DIR}: ${missing[*]}; build them with: make build-control-plane" >&2
        return 3
    fi
    printf '%s\n' "${BIN_DIR}"
}

main() {
    mkdir -p "${BIN_DIR}"
    exec 9>"${BIN_DIR}/.build.lock"
    if ! flock -n 9; then
        log "another build holds ${BIN_DIR}/.build.lock; waiting for it"
        flock 9
    fi
    log "$(go version), bin dir ${BIN_DIR}"
    local i=0 name step_start
    for name in "${BINARIES[@]}"; do
        i=$((i + 1))
        if is_runnable "${name}"; then
            log "${name} already built (${i}/${TOTAL}), skipping"
            continue
        fi
        step_start=${SECONDS}
        log "building ${name} (${i}/${TOTAL})..."
        build_one "${name}"
        log "built ${name} (${i}/${TOTAL}) in $((SECONDS - step_start))s"
    done
    rm -rf "${BIN_DIR}/.gobin"
    log "all ${TOTAL} binaries ready"
    printf '%s\n' "${BIN_DIR}"
}

if [[ "${1:-}" == "--check" ]]; then
    check
else
    main "$@"
fi
