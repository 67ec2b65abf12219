# skylane-gateway: REST API for episodes, the episode registry, and the Rerun recorder.
# Build from the repository root:  docker build -f services/gateway/Dockerfile .
# Installs only this service's package and what its pyproject.toml needs; runs as a non-root user.
FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/gateway /src/services/gateway
RUN pip install --prefix=/install /src/schemas /src/libs/core /src/services/gateway

FROM python:3.11-slim-bookworm
RUN useradd --create-home --uid 10001 skylane \
 && mkdir -p /runs /config && chown skylane:skylane /runs /config
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.gateway"]
