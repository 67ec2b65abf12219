# skylane-uav-agent: the edge agents: semantic directive, motion decoder, DDQN handover, reflection.
# Build from the repository root:  docker build -f services/uav-agent/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
# The base image: any Debian-like image with python 3.11 as `python` and pip (scripts/test-containers.sh builds
# one with debootstrap where the official image cannot be pulled).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY libs/cognition /src/libs/cognition
COPY services/uav-agent /src/services/uav-agent
# Where torch comes from: PyTorch's CPU index by default (the PyPI wheel would bring CUDA and 15 nvidia-*
# wheels); --build-arg TORCH_PIP_ARGS="--find-links /wheels" takes a wheel from docker/wheels/ instead.
ARG TORCH_PIP_ARGS="--extra-index-url https://download.pytorch.org/whl/cpu"
COPY docker/wheels /wheels
RUN pip install --prefix=/install ${TORCH_PIP_ARGS} /src/schemas /src/libs/core /src/libs/cognition /src/services/uav-agent

FROM ${BASE_IMAGE}
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.uav_agent"]
