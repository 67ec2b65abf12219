# skylane-haps-meta: the HAPS meta-controller (Offload / Recall / Idle).
# Build from the repository root:  docker build -f services/haps-meta/Dockerfile .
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
COPY services/haps-meta /src/services/haps-meta
RUN pip install --prefix=/install /src/schemas /src/libs/core /src/libs/cognition /src/services/haps-meta

FROM ${BASE_IMAGE}
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.haps_meta"]
