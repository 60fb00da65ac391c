# swarmtrack as containers: one zenoh router, the world-sim (recorder), the coordinator and
# a scalable pool of agents, all from the one image of ./Dockerfile.
#
#   docker compose up --build                         # fig8-ring, 10 agents
#   SWARM_SCENARIO=fig3 docker compose up --build     # another shipped scenario
#   docker compose up --build --scale agent=8         # 8 agents, ids claimed automatically
#   docker compose --profile standby up --build       # and a hot standby coordinator
#
# Variables (all optional):
#   SWARM_SCENARIO  shipped scenario name              (default fig8-ring)
#   SWARM_RUN       run name: key prefix swarm/RUN/ and the log file logs/RUN.mcap
#                                                      (default compose)
#   SWARM_MODE      realtime | lockstep                (default realtime)
#   SWARM_AGENTS    agent replicas when not --scale'd (default 10, fig8-ring's team;
#                   the coordinator waits up to 30 s for the scenario's agents, then
#                   plans for those alive)
#   SWARM_UID/GID   the (non-root) uid:gid worldsim runs as: it must be able to write the
#                   bind-mounted ./logs, so create ./logs first and
#                   `export SWARM_UID=$(id -u) SWARM_GID=$(id -g)` (default 1000:1000)
#   SWARM_ROUTER_BIND, SWARM_ROUTER_PORT  where the host publishes the router
#                   (default 127.0.0.1:7447; 0.0.0.0 lets roles on other hosts join)
#   SWARM_IMAGE     the image's name (default swarmtrack:latest)
#   SWARM_BASE_IMAGE  the Dockerfile's base image (default python:3.11-slim)
#
# Every role is a zenoh client of the router, reached by its service name
# (tcp/router:7447), multicast scouting off (swarm's transport default), so nothing
# depends on multicast working on the container network. docs/deployment.md covers
# several machines and the locked-down (TLS + access control) bus.
name: swarmtrack

# One image, built once: only the router has `build:` (and tags the image); every other
# service runs that image by name and never pulls it (`pull_policy: never`: there is
# nothing to pull, the image is this project's own). Every service sharing `build:` made
# `docker compose up --build` build the same image four times.
x-image: &image
  image: ${SWARM_IMAGE:-swarmtrack:latest}
  init: true

x-client: &client
  <<: *image
  pull_policy: never
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    <<: *image
    build:
      context: .
      args:
        # the Dockerfile's base; SWARM_BASE_IMAGE names one the daemon has locally
        # (docs/deployment.md, "A base image made locally")
        BASE_IMAGE: ${SWARM_BASE_IMAGE:-python:3.11-slim}
    pull_policy: never  # build it when it is missing (or with --build); never pull it
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "${SWARM_ROUTER_BIND:-127.0.0.1}:${SWARM_ROUTER_PORT:-7447}:7447"
    healthcheck:
      # healthy once the router accepts TCP connections on its zenoh port
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 2s
      timeout: 3s
      retries: 15
      start_period: 10s
    restart: unless-stopped

  worldsim:
    <<: *client
    command:
      - worldsim
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tcp/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
      - --log
      - /app/logs/${SWARM_RUN:-compose}.mcap
    user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
    volumes:
      - ./logs:/app/logs
    # time to flush and close the MCAP log on `docker compose down`/Ctrl-C
    stop_grace_period: 15s

  # --standby: alone it wins the election and leads; restarted while the standby service
  # below leads, it stands by in its turn (without the flag it would be refused, exit 3)
  coordinator:
    <<: *client
    command:
      - coordinator
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tcp/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
      - --name
      - coordinator
      - --standby
    restart: on-failure:3

  # a hot standby coordinator, only with `docker compose --profile standby up`: it takes
  # over when the coordinator is lost (docs/deployment.md, "A standby coordinator")
  coordinator-standby:
    <<: *client
    profiles: ["standby"]
    command:
      - coordinator
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tcp/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
      - --name
      - standby
      - --standby
    restart: on-failure:3

  agent:
    <<: *client
    # --id auto: each replica claims the lowest free id through zenoh liveliness, so
    # `--scale agent=N` needs no per-replica configuration
    command:
      - agent
      - --id
      - auto
      - --scenario
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tcp/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
    deploy:
      replicas: ${SWARM_AGENTS:-10}
    restart: on-failure:3
