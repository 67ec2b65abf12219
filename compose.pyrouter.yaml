# The stack with the project's own router instead of the eclipse/zenoh image (a machine that cannot pull it):
#
#   docker compose -f compose.yaml -f compose.pyrouter.yaml up      (Compose 1.29: docker-compose -f … -f … up)
#
# Service zenohd keeps its name, so every client's tcp/zenohd:7447 reaches it; it runs
# `python -m skylane.bus.router` (the launcher's router session: eclipse-zenoh in router mode, no multicast
# scouting) in a Skylane image, which every image has (skylane-core). scripts/test-containers.sh uses it.
services:
  zenohd:
    image: skylane/haps-meta:0.1.0
    command: ["python", "-m", "skylane.bus.router", "--listen", "tcp/0.0.0.0:7447"]
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 5s
      timeout: 3s
      retries: 10
