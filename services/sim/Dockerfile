# skylane-sim: Physics (PyBullet or vectorized numpy) and the episode clock.
# Build from the repository root:  docker build -f services/sim/Dockerfile .
FROM python:3.11-slim AS build
WORKDIR /src
COPY schemas /src/schemas
COPY libs/core /src/libs/core
COPY services/sim /src/services/sim
RUN pip install --no-cache-dir --prefix=/install /src/schemas /src/libs/core /src/services/sim

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skylane
COPY --from=build /install /usr/local
USER skylane
WORKDIR /home/skylane
ENV PYTHONUNBUFFERED=1
CMD ["python", "-m", "skylane.sim"]
