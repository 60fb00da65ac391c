# The locked-down bus as a compose overlay: TLS on every link and the access-control
# policy of deploy/gen_acl.py, each role under its own identity (usrpwd over TLS).
#
#   deploy/gen-certs.sh -n 4                          # CA, router and client certificates
#   python deploy/gen_acl.py 4 compose --tls -o deploy/acl
#   mkdir -p logs && export SWARM_UID=$(id -u) SWARM_GID=$(id -g)
#   docker compose -f docker-compose.yml -f deploy/compose.locked.yml up --build
#
# Identities are per agent, so agents are services agent-0 .. agent-3 with explicit ids
# (the scalable `agent` service is scaled to 0): an agent holding agent-1's password can
# only ever act as agent 1. For more agents, regenerate both with the new N and add
# services below. The containers run as SWARM_UID:SWARM_GID because the generated
# configs and keys are 0600 files of the user who generated them. The run name must be
# the one the policy was generated for (SWARM_RUN, default compose).

x-locked: &locked
  user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
  volumes:
    - ./deploy/acl:/app/deploy/acl:ro
    - ./deploy/certs:/app/deploy/certs:ro

x-agent: &agent
  <<: *locked
  image: ${SWARM_IMAGE:-swarmtrack:latest}
  pull_policy: never  # the image docker-compose.yml's router builds (once), never pulled
  init: true
  depends_on:
    router:
      condition: service_healthy
  restart: on-failure:3

services:
  router:
    <<: *locked
    command: ["router", "--listen", "tls/0.0.0.0:7447", "--zenoh-config", "deploy/acl/router.json5"]

  worldsim:
    <<: *locked
    command:
      - worldsim
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tls/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
      - --log
      - /app/logs/${SWARM_RUN:-compose}.mcap
      - --zenoh-config
      - deploy/acl/worldsim.json5
    volumes:
      - ./logs:/app/logs
      - ./deploy/acl:/app/deploy/acl:ro
      - ./deploy/certs:/app/deploy/certs:ro

  coordinator:
    <<: *locked
    command:
      - coordinator
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tls/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
      - --zenoh-config
      - deploy/acl/coordinator.json5
      - --name
      - coordinator
      - --standby

  # with --profile standby: the hot standby under the coordinator's identity
  coordinator-standby:
    <<: *locked
    command:
      - coordinator
      - ${SWARM_SCENARIO:-fig8-ring}
      - --run
      - ${SWARM_RUN:-compose}
      - --connect
      - tls/router:7447
      - --mode
      - ${SWARM_MODE:-realtime}
      - --zenoh-config
      - deploy/acl/coordinator.json5
      - --name
      - standby
      - --standby

  agent:
    deploy:
      replicas: 0

  agent-0:
    <<: *agent
    command: [agent, --id, "0", --scenario, "${SWARM_SCENARIO:-fig8-ring}", --run, "${SWARM_RUN:-compose}",
              --connect, tls/router:7447, --mode, "${SWARM_MODE:-realtime}", --zenoh-config, deploy/acl/agent-0.json5]
  agent-1:
    <<: *agent
    command: [agent, --id, "1", --scenario, "${SWARM_SCENARIO:-fig8-ring}", --run, "${SWARM_RUN:-compose}",
              --connect, tls/router:7447, --mode, "${SWARM_MODE:-realtime}", --zenoh-config, deploy/acl/agent-1.json5]
  agent-2:
    <<: *agent
    command: [agent, --id, "2", --scenario, "${SWARM_SCENARIO:-fig8-ring}", --run, "${SWARM_RUN:-compose}",
              --connect, tls/router:7447, --mode, "${SWARM_MODE:-realtime}", --zenoh-config, deploy/acl/agent-2.json5]
  agent-3:
    <<: *agent
    command: [agent, --id, "3", --scenario, "${SWARM_SCENARIO:-fig8-ring}", --run, "${SWARM_RUN:-compose}",
              --connect, tls/router:7447, --mode, "${SWARM_MODE:-realtime}", --zenoh-config, deploy/acl/agent-3.json5]
