# skylane-gateway: REST API for episodes, the episode registry, and the Rerun recorder.
# Build from the repository root:  docker build -f services/gateway/Dockerfile .
FROM python:3.11-slim AS build
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/gateway /src/services/gateway
RUN pip install --no-cache-dir --prefix=/install /src/schemas /src/libs/core /src/services/gateway

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.gateway"]
