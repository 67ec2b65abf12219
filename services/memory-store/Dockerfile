# skylane-memory-store: Episodic vector memory for both tiers (SQLite + FAISS).
# Build from the repository root:  docker build -f services/memory-store/Dockerfile .
FROM python:3.11-slim AS build
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/memory-store /src/services/memory-store
RUN pip install --no-cache-dir --prefix=/install /src/schemas /src/libs/core /src/services/memory-store

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.memory_store"]
