# skylane-haps-meta: The HAPS meta-controller: Offload / Recall / Idle on the slow timescale.
# Build from the repository root:  docker build -f services/haps-meta/Dockerfile .
FROM python:3.11-slim AS build
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY libs/cognition /src/libs/cognition
COPY services/haps-meta /src/services/haps-meta
RUN pip install --no-cache-dir --prefix=/install /src/schemas /src/libs/core /src/libs/cognition /src/services/haps-meta

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.haps_meta"]
