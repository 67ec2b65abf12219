# skylane-channel: radio links, associations, quotas and HAPS capacity (the network side).
# Build from the repository root:  docker build -f services/channel/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/channel /src/services/channel
RUN pip install --prefix=/install /src/schemas /src/libs/core /src/services/channel

FROM python:3.11-slim-bookworm
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.channel"]
