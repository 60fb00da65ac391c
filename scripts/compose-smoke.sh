#!/usr/bin/env bash
# End-to-end smoke test of the container deployment, with a real docker daemon.
# Not run in CI (CI has no docker engine); run it by hand before a release:
#
#   scripts/compose-smoke.sh                     # fig8-ring, 4 agents, lockstep
#   SWARM_SCENARIO=fig3 scripts/compose-smoke.sh
#   SMOKE_AGENTS=8 SMOKE_TIMEOUT=900 scripts/compose-smoke.sh
#
# It builds the image, starts docker-compose.yml with `--scale agent=N` under a throw-away
# project name and run name, waits for the world-sim to finish the run (its container
# exits), then checks that worldsim exited 0, that logs/RUN.mcap exists and is a valid MCAP
# file that holds poses from N distinct agent ids (read back inside the image); it always tears
# the project down (containers, network) and prints the services' logs on failure.
#
# Environment: SWARM_SCENARIO (default fig8-ring), SWARM_MODE (default lockstep: runs as
# fast as the solver allows and ends by itself), SMOKE_AGENTS (default 4), SMOKE_TIMEOUT
# seconds (default 600), SMOKE_KEEP=1 to leave the log file in ./logs. Exit 0 = passed.
#
# A daemon that cannot pull from a registry: SWARM_BASE_IMAGE names a base image it has
# locally (the Dockerfile's BASE_IMAGE build argument, default python:3.11-slim), e.g. one
# made with debootstrap and `docker import` (docs/deployment.md, "A base image made
# locally"); nothing else is pulled (the Dockerfile has no `# syntax=` frontend, and the
# services other than the router use the image it builds, `pull_policy: never`):
#
#   SWARM_BASE_IMAGE=swarmtrack-base:bookworm scripts/compose-smoke.sh
set -euo pipefail

cd "$(dirname "$0")/.."

agents="${SMOKE_AGENTS:-4}"
timeout_s="${SMOKE_TIMEOUT:-600}"
export SWARM_SCENARIO="${SWARM_SCENARIO:-fig8-ring}"
export SWARM_MODE="${SWARM_MODE:-lockstep}"
export SWARM_RUN="${SWARM_RUN:-smoke-$(date +%s)}"
export SWARM_UID="$(id -u)" SWARM_GID="$(id -g)"   # worldsim writes ./logs as you
export COMPOSE_PROJECT_NAME="swarmtrack-smoke-$$"
log="logs/${SWARM_RUN}.mcap"

say() { printf '\n== %s\n' "$*"; }
dc() { docker compose -f docker-compose.yml "$@"; }

command -v docker >/dev/null || { echo "compose-smoke: docker not found" >&2; exit 2; }
docker info >/dev/null 2>&1 || { echo "compose-smoke: no docker daemon reachable" >&2; exit 2; }
docker compose version >/dev/null || { echo "compose-smoke: the docker compose plugin is missing" >&2; exit 2; }
if [[ -n "${SWARM_BASE_IMAGE:-}" ]]; then
  export SWARM_BASE_IMAGE
  docker image inspect "$SWARM_BASE_IMAGE" >/dev/null 2>&1 \
    || { echo "compose-smoke: SWARM_BASE_IMAGE=$SWARM_BASE_IMAGE is not an image this daemon has (docker images)" >&2; exit 2; }
fi

status=1
cleanup() {
  if [[ $status -ne 0 ]]; then
    say "FAILED: service logs"
    dc logs --no-color --tail 80 || true
  fi
  say "tearing down $COMPOSE_PROJECT_NAME"
  dc down --volumes --remove-orphans --timeout 20 || true
  if [[ "${SMOKE_KEEP:-0}" != 1 ]]; then rm -f "$log"; fi
}
trap cleanup EXIT

mkdir -p logs

say "validating docker-compose.yml"
dc config --quiet

say "building the image (once: only the router service builds it)${SWARM_BASE_IMAGE:+ from $SWARM_BASE_IMAGE}"
dc build

say "starting: scenario=$SWARM_SCENARIO mode=$SWARM_MODE run=$SWARM_RUN agents=$agents"
dc up -d --scale agent="$agents"

say "waiting (up to ${timeout_s}s) for worldsim to finish the run"
deadline=$(( $(date +%s) + timeout_s ))
ws_id="$(dc ps -aq worldsim)"
[[ -n "$ws_id" ]] || { echo "compose-smoke: no worldsim container" >&2; exit 1; }
while [[ "$(docker inspect -f '{{.State.Status}}' "$ws_id")" != "exited" ]]; do
  if (( $(date +%s) > deadline )); then
    echo "compose-smoke: worldsim still running after ${timeout_s}s" >&2; exit 1
  fi
  # a role that died for good fails the run early
  for svc in router coordinator; do
    st="$(docker inspect -f '{{.State.Status}} {{.State.ExitCode}}' "$(dc ps -aq "$svc")" 2>/dev/null || echo "missing 1")"
    if [[ "$st" == "exited "[1-9]* || "$st" == missing* ]]; then
      echo "compose-smoke: $svc is $st" >&2; exit 1
    fi
  done
  sleep 2
done

code="$(docker inspect -f '{{.State.ExitCode}}' "$ws_id")"
say "worldsim exited with $code"
[[ "$code" == 0 ]] || exit 1

say "checking $log"
[[ -s "$log" ]] || { echo "compose-smoke: $log missing or empty" >&2; exit 1; }
# the MCAP magic at both ends: 0x89 'MCAP0' \r \n
head -c 8 "$log" | od -An -tx1 | grep -q '89 4d 43 41 50 30 0d 0a' \
  || { echo "compose-smoke: $log does not start with the MCAP magic" >&2; exit 1; }
tail -c 8 "$log" | od -An -tx1 | grep -q '89 4d 43 41 50 30 0d 0a' \
  || { echo "compose-smoke: $log is truncated (no MCAP footer magic)" >&2; exit 1; }
n_containers="$(dc ps -aq agent | wc -l | tr -d ' ')"
[[ "$n_containers" == "$agents" ]] \
  || { echo "compose-smoke: $n_containers agent containers, wanted $agents" >&2; exit 1; }
# read the log back inside the image (the mcap package is a dependency): it must hold
# messages, the run's report, and poses from every scaled agent under distinct ids
dc run --rm --no-deps -T --entrypoint python3 worldsim - "/app/logs/${SWARM_RUN}.mcap" "$agents" <<'PY'
import re, sys
from mcap.reader import make_reader
path, want = sys.argv[1], int(sys.argv[2])
with open(path, "rb") as f:
    summary = make_reader(f).get_summary()
topics = {c.topic for c in summary.channels.values()}
ids = {m.group(1) for t in topics if (m := re.fullmatch(r"swarm/[^/]+/agent/(\d+)/pose", t))}
count = summary.statistics.message_count if summary.statistics else 0
print(f"{path}: {count} messages on {len(topics)} channels, poses from {len(ids)} agents")
ok = count > 0 and len(ids) == want and any(t.endswith("/coordinator/report") for t in topics)
sys.exit(0 if ok else 1)
PY

status=0
say "PASSED: $SWARM_SCENARIO with $agents agents, log $log"
