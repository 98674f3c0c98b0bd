# pets in a container. The install steps are those of .ci/run (the README's commands).
#   docker build -t pets .                                           # CPU image, CPU torch wheel
#   docker build --build-arg BASE=nvidia/cuda:12.4.1-runtime-ubuntu22.04 \
#       --build-arg TORCH_INDEX=https://download.pytorch.org/whl/cu124 -t pets:cuda .
#   docker build --build-arg EXTRAS="[video,plot,sweep]" -t pets:full .   # MP4, plots, Ray sweeps
# A local torch wheel instead of an index (how docker/check.sh builds it where no index is
# reachable): --build-arg TORCH=/wheels/torch-....whl --build-arg TORCH_INDEX= with the wheel's
# folder mounted at /wheels (podman build -v DIR:/wheels:ro).
ARG BASE=python:3.11-slim
FROM ${BASE}

# The torch that pip installs, and the index it comes from first: PyTorch's CPU index by default
# (the public index's torch==2.13.0 is the multi-GB CUDA build); empty: the public index only.
ARG TORCH="torch==2.13.0"
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
# Optional extras of the package: "[video]" (MP4 through ffmpeg), "[plot]" (pets.plot), "[sweep]"
# (Ray), e.g. "[video,plot,sweep]". The default image trains, evaluates and writes GIFs.
ARG EXTRAS=""
ARG DEBIAN_FRONTEND=noninteractive
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1

# Off-screen MuJoCo rendering: OSMesa on CPU, the EGL loader for a GPU's driver, and a
# Python with venv where the base image has none (CUDA images).
RUN apt-get update -qq \
    && apt-get install -y -qq --no-install-recommends libosmesa6 libegl1 \
    && (python3 -m venv --help > /dev/null 2>&1 || apt-get install -y -qq --no-install-recommends python3 python3-venv) \
    && apt-get clean && rm -rf /var/lib/apt/lists/*

WORKDIR /app
ENV VIRTUAL_ENV=/app/.venv PATH=/app/.venv/bin:$PATH
# torch first, in its own layer: code changes do not reinstall it.
RUN python3 -m venv .venv \
    && pip install -q ${TORCH_INDEX:+--index-url "$TORCH_INDEX" --extra-index-url https://pypi.org/simple} "$TORCH"
COPY . /app
RUN pip install -q -e ".${EXTRAS}"

# Runs (checkpoints, TensorBoard events, buffers) go to the mounted volume.
VOLUME ["/app/runs"]
ENTRYPOINT ["python", "train.py"]
CMD ["--config", "configs/cartpole.yaml"]
