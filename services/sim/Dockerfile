# skylane-sim: physics and the episode clock.
# Build from the repository root:  docker build -f services/sim/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
# Layers: the third-party dependencies first, from the pyproject files alone (rebuilt only when one of them
# changes), then the Skylane sources with --no-deps (all that a source change rebuilds: seconds).
# The base image: any Debian-like image with python 3.11 as `python` and pip (scripts/test-containers.sh builds
# one with debootstrap where the official image cannot be pulled).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
# 1. Third-party dependencies into /deps (docker/deps.py lists them from the pyproject files), and the build
#    backend (hatchling) into the build stage's python for the no-deps install below.
COPY docker/deps.py /src/docker/deps.py
COPY schemas/pyproject.toml /src/schemas/pyproject.toml
COPY libs/core/pyproject.toml /src/libs/core/pyproject.toml
COPY services/sim/pyproject.toml /src/services/sim/pyproject.toml
RUN python /src/docker/deps.py /src/schemas /src/libs/core /src/services/sim >/src/requirements.txt \
 && pip install --prefix=/deps -r /src/requirements.txt \
 && pip install $(python /src/docker/deps.py --build /src/schemas /src/libs/core /src/services/sim)
# 2. The Skylane packages from source, without dependencies.
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/sim /src/services/sim
RUN pip install --prefix=/install --no-deps --no-build-isolation /src/schemas /src/libs/core /src/services/sim

FROM ${BASE_IMAGE}
RUN useradd --create-home --uid 10001 skylane \
 && mkdir -p /runs && chown skylane:skylane /runs
# The dependencies' layer first: the same files after a source change, so docker reuses it.
COPY --from=build /deps /usr/local
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
# numba's kernels loaded once as the user that runs the service (docker/warm_up.py): its ~/.cache/numba then
# holds them and a container's start loads them instead of compiling them (tens of seconds on a loaded machine).
COPY docker/warm_up.py /tmp/warm_up.py
RUN python /tmp/warm_up.py sim
# The code's commit (skylane.runtime.version: an image has no .git), last so a new commit rebuilds only this layer.
ARG SKYLANE_GIT_COMMIT=
ARG SKYLANE_GIT_DIRTY=
ENV PYTHONUNBUFFERED=1 SKYLANE_GIT_COMMIT=${SKYLANE_GIT_COMMIT} SKYLANE_GIT_DIRTY=${SKYLANE_GIT_DIRTY}
CMD ["python", "-m", "skylane.sim"]
