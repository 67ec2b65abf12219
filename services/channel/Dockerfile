# skylane-channel: Radio links, associations, quotas and HAPS capacity: the network side of the world.
# Build from the repository root:  docker build -f services/channel/Dockerfile .
FROM python:3.11-slim AS build
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/channel /src/services/channel
RUN pip install --no-cache-dir --prefix=/install /src/schemas /src/libs/core /src/services/channel

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.channel"]
