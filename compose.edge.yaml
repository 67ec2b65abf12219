# Edge/cloud split over two hosts: the HAPS tier, the memory, the sim and the gateway on a central host, the
# agent hosts on edge hosts, one router per host, the routers meshed (docs/deploy.md, "Several hosts").
#
#   central:  docker compose -p skylane -f compose.yaml -f compose.edge.yaml up -d \
#               zenohd memory-store channel haps-meta sim gateway
#   edge:     SKYLANE_CENTRAL_ROUTER=tcp/<central host>:7447 \
#             docker compose -p skylane-edge -f compose.yaml -f compose.edge.yaml up -d zenohd uav-agent
#             (more agent hosts: --scale uav-agent=N)
#
# (Compose 1.29: docker-compose, same arguments.) Every service stays a client of its own host's router
# (tcp/zenohd:7447, as in compose.yaml); the edge router dials the central one, whose port is published for
# it (SKYLANE_ROUTER_BIND, default 0.0.0.0: reachable from the edge hosts; SKYLANE_ROUTER_PORT). On the central
# host leave SKYLANE_CENTRAL_ROUTER unset: its router only listens. The router is the project's own
# (`python -m skylane.bus.router`, as compose.pyrouter.yaml; SKYLANE_ROUTER_CONNECT names the routers it
# meshes with). The same roles over TLS with access control between the routers: docs/deploy/zenoh-mesh-*.json.
# tests/mesh runs this split in two network namespaces, cuts the link mid-episode and checks the outcome.
services:
  zenohd:
    image: skylane/haps-meta:0.1.0
    command: ["python", "-m", "skylane.bus.router", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      SKYLANE_ROUTER_CONNECT: ${SKYLANE_CENTRAL_ROUTER:-}
    ports:
      - "${SKYLANE_ROUTER_BIND:-0.0.0.0}:${SKYLANE_ROUTER_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 5s
      timeout: 3s
      retries: 10
