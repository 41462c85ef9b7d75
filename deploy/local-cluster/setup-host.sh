#!/usr/bin/env bash
# Install the Debian packages the local cluster's real node and the image build need
# (containerd, runc, CNI plugins, buildah, debootstrap), when missing. Idempotent: with all
# present it only says so. Not root: one line saying what to run instead.
set -euo pipefail

PACKAGES=(containerd runc containernetworking-plugins buildah debootstrap)
missing=()
for package in "${PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "${package}" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("${package}")
    fi
done
if [[ ${#missing[@]} -eq 0 ]]; then
    echo "[setup-host] Debian packages present: ${PACKAGES[*]}" >&2
    exit 0
fi
if [[ "$(id -u)" != 0 ]]; then
    echo "[setup-host] missing Debian packages; run: sudo apt-get install -y ${missing[*]}" >&2
    exit 1
fi
echo "[setup-host] installing ${missing[*]}" >&2
start=${SECONDS}
DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}" >&2
echo "[setup-host] installed in $((SECONDS - start))s" >&2
