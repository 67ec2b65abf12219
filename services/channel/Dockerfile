# skylane-channel: radio links, associations, quotas and HAPS capacity (the network side).
# Build from the repository root:  docker build -f services/channel/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
# The base image: any Debian-like image with python 3.11 as `python` and pip (scripts/test-containers.sh builds
# one with debootstrap where the official image cannot be pulled).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/channel /src/services/channel
RUN pip install --prefix=/install /src/schemas /src/libs/core /src/services/channel

FROM ${BASE_IMAGE}
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
# Compile the channel's kernels into numba's cache beside the package now, so that a container's first
# episode loads them (~0.2 s) instead of compiling them (~7 s); on another CPU model numba compiles again.
RUN python -c "from skylane.channel.model import ChannelModel; from skylane.schemas import ChannelConfig; ChannelModel(ChannelConfig(), 1)"
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.channel"]
