#!/usr/bin/env bash
# CI's Docker stage: run docker/check.sh when the files the image is built from changed since
# the last recorded check (docker/checked.sha256, written by a passing check.sh); otherwise say
# in one line that it is skipped and why. `--hash` prints the current hash of those files.
set -euo pipefail
cd "$(dirname "$0")/.."
INPUTS=(Dockerfile .dockerignore pyproject.toml docker/check.sh)
current=$(cat "${INPUTS[@]}" | sha256sum | cut -d' ' -f1)
if [[ ${1:-} == --hash ]]; then
    echo "$current"
    exit 0
fi
recorded=$(cat docker/checked.sha256 2>/dev/null || true)
if [[ $current == "$recorded" ]]; then
    echo "docker check skipped: ${INPUTS[*]} are unchanged since the last passing check (docker/checked.sha256)"
else
    echo "docker check: ${INPUTS[*]} changed since the last passing check; building and running the image"
    bash docker/check.sh
fi
