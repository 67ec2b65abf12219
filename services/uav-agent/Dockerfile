# skylane-uav-agent: UAV edge agents (a pool per process): semantic directive, motion decoder, DDQN handover, reflection.
# Build from the repository root:  docker build -f services/uav-agent/Dockerfile .
FROM python:3.11-slim AS build
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY libs/cognition /src/libs/cognition
COPY services/uav-agent /src/services/uav-agent
RUN pip install --no-cache-dir --prefix=/install --extra-index-url https://download.pytorch.org/whl/cpu /src/schemas /src/libs/core /src/libs/cognition /src/services/uav-agent

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.uav_agent"]
