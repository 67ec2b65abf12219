# skylane-memory-store: episodic vector memory for both tiers (SQLite + FAISS).
# Build from the repository root:  docker build -f services/memory-store/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
# The base image: any Debian-like image with python 3.11 as `python` and pip (scripts/test-containers.sh builds
# one with debootstrap where the official image cannot be pulled).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/memory-store /src/services/memory-store
RUN pip install --prefix=/install /src/schemas /src/libs/core /src/services/memory-store

FROM ${BASE_IMAGE}
RUN useradd --create-home --uid 10001 skylane \
 && mkdir -p /data && chown skylane:skylane /data
COPY --from=build /install /usr/local
# Compile the exact index's kernels into numba's cache beside the package now, so that a container's start
# loads them instead of compiling them (~5 s); on another CPU model numba compiles again.
RUN python -c "from skylane.memory_store.exact import warm_up; warm_up()"
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.memory_store"]
