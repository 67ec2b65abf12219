# skylane-gateway: REST API for episodes, the episode registry, and the Rerun recorder.
# Build from the repository root:  docker build -f services/gateway/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
# The base image: any Debian-like image with python 3.11 as `python` and pip (scripts/test-containers.sh builds
# one with debootstrap where the official image cannot be pulled).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/gateway /src/services/gateway
RUN pip install --prefix=/install /src/schemas /src/libs/core /src/services/gateway

FROM ${BASE_IMAGE}
RUN useradd --create-home --uid 10001 skylane \
 && mkdir -p /runs /config && chown skylane:skylane /runs /config
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.gateway"]
