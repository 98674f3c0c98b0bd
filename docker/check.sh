#!/usr/bin/env bash
# Build the project's Dockerfile as it is and train the debug preset inside the image, then
# check that the run directory, TensorBoard events and a checkpoint reach the mounted runs
# folder. Prints the build time and the image size; on success records the hash of the files
# the image is built from in docker/checked.sha256 (what docker/ci.sh compares against).
#
#   bash docker/check.sh
#
# With a working Docker engine it uses docker and the Dockerfile's defaults. Without one it
# uses podman (installed with mmdebstrap from Debian's packages if missing) on a Debian
# bookworm base made by mmdebstrap (Python 3.11, as python:3.11-slim; cached in
# docker/.cache), builds with the host's CA certificates mounted (for builds behind an
# inspecting proxy), and passes the local CPU torch wheel as a build argument, mounted rather
# than copied. Where `podman run` cannot start a container (no rlimit rights, as here), the
# container's root is mounted and its entry point run in it with chroot, with the image's
# environment and working directory.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
TAG=${PETS_IMAGE_TAG:-localhost/pets:check}
CACHE=$ROOT/docker/.cache
RUNS=$(mktemp -d /tmp/pets-docker-runs.XXXXXX)
TORCH_VERSION=2.13.0

build_args=()
if docker info > /dev/null 2>&1; then
    engine=docker
else
    engine=podman
    if ! command -v podman > /dev/null || ! command -v mmdebstrap > /dev/null; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq podman mmdebstrap > /dev/null
    fi
    mkdir -p "$CACHE"
    base=localhost/debian-py:bookworm-slim
    if ! podman image exists $base; then
        if [[ ! -f $CACHE/debian-py-bookworm-slim.tar ]]; then
            # As debian:bookworm-slim (under python:3.11-slim): no manuals, docs or locales,
            # also for what the Dockerfile installs later (the rules stay in /etc/dpkg).
            echo "making the base image with mmdebstrap (about 90 s)"
            mmdebstrap --quiet --variant=minbase --include=python3,python3-venv,ca-certificates \
                --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/doc/*' \
                --dpkgopt='path-include=/usr/share/doc/*/copyright' --dpkgopt='path-exclude=/usr/share/locale/*' \
                --dpkgopt='path-exclude=/usr/share/info/*' bookworm "$CACHE/debian-py-bookworm-slim.part.tar"
            mv "$CACHE/debian-py-bookworm-slim.part.tar" "$CACHE/debian-py-bookworm-slim.tar"
        fi
        podman import "$CACHE/debian-py-bookworm-slim.tar" $base > /dev/null
    fi
    build_args+=(--isolation chroot --network host -v /etc/ssl/certs:/etc/ssl/certs:ro --build-arg BASE=$base)
    # The CPU torch wheel from this machine's pip (no index needed inside the build).
    wheels=$CACHE/wheels
    mkdir -p "$wheels"
    if ! ls "$wheels"/torch-$TORCH_VERSION*.whl > /dev/null 2>&1; then
        python3 -m pip download -q --no-deps --only-binary=:all: "torch==$TORCH_VERSION" -d "$wheels"
    fi
    wheel=$(basename "$(ls "$wheels"/torch-$TORCH_VERSION*.whl | head -1)")
    build_args+=(-v "$wheels:/wheels:ro" --build-arg "TORCH=/wheels/$wheel" --build-arg TORCH_INDEX=)
fi

echo "== building $TAG with $engine"
start=$(date +%s)
$engine build "${build_args[@]}" -t "$TAG" .
build_s=$(( $(date +%s) - start ))
size=$($engine image inspect "$TAG" --format '{{.Size}}')
echo "built in ${build_s} s; image size $(python3 -c "print(f'{$size / 1e9:.2f} GB')")"

echo "== the image's entry point on the debug preset (runs folder: $RUNS)"
args=(--config configs/debug.yaml progress=false)
if ! $engine run --rm -v "$RUNS:/app/runs" "$TAG" "${args[@]}" 2> /tmp/pets-docker-run.err; then
    if [[ $engine != podman ]] || ! grep -q "setrlimit" /tmp/pets-docker-run.err; then
        cat /tmp/pets-docker-run.err
        echo "FAIL: the container's run failed"
        exit 1
    fi
    echo "($engine run failed: $(tail -1 /tmp/pets-docker-run.err); running the container's root with chroot)"
    container=$(podman create -v "$RUNS:/app/runs" "$TAG" "${args[@]}")
    trap 'podman umount "$container" > /dev/null; podman rm "$container" > /dev/null' EXIT
    rootfs=$(podman mount "$container")
    workdir=$(podman image inspect "$TAG" --format '{{.Config.WorkingDir}}')
    mapfile -t image_env < <(podman image inspect "$TAG" --format '{{range .Config.Env}}{{println .}}{{end}}')
    entrypoint=$(podman image inspect "$TAG" --format '{{join .Config.Entrypoint " "}}')
    mkdir -p "$rootfs/app/runs"
    unshare -m sh -c "mount -t proc proc '$rootfs/proc' && mount --bind '$RUNS' '$rootfs/app/runs' \
        && chroot '$rootfs' /usr/bin/env -i ${image_env[*]} HOME=/root /bin/sh -c 'cd $workdir && exec $entrypoint ${args[*]}'"
fi

echo "== what reached the runs folder"
run_dir=$(find "$RUNS" -mindepth 1 -maxdepth 1 -type d | head -1)
[[ -n $run_dir ]] || { echo "FAIL: no run directory in $RUNS"; exit 1; }
ls "$run_dir"
ls "$run_dir"/events.out.tfevents.* > /dev/null || { echo "FAIL: no TensorBoard events"; exit 1; }
ls "$run_dir"/checkpoints/trial_*.pt > /dev/null || { echo "FAIL: no checkpoint"; exit 1; }
echo "OK: $(basename "$run_dir") with events and $(ls "$run_dir"/checkpoints/*.pt | wc -l) checkpoints"
bash docker/ci.sh --hash > docker/checked.sha256
echo "recorded $(cat docker/checked.sha256) in docker/checked.sha256 (build ${build_s} s, image $size bytes)"
