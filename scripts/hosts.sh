#!/usr/bin/env bash
# Test "hosts" on one machine: network namespaces joined to one bridge by veth pairs
# (issue #17). Needs root and iproute2. Nothing is added to the root namespace: the bridge
# lives in a namespace of its own, so the hosts reach each other and nothing else.
#
#   scripts/hosts.sh up N            # namespaces PREFIXh1 .. PREFIXhN and PREFIXbr
#   scripts/hosts.sh down [N]        # remove them (every PREFIXh* and PREFIXbr; N is ignored)
#   scripts/hosts.sh addr I          # host I's address: 10.213.0.I
#   scripts/hosts.sh link I down|up  # cut / restore host I's link (its cable, at the bridge)
#   scripts/hosts.sh exec I CMD ...  # run CMD on host I (ip netns exec keeps the environment)
#   scripts/hosts.sh list            # the namespaces of this prefix
#   scripts/hosts.sh clean           # remove every st<PID>... namespace whose PID is gone
#
# Host I (1 <= I <= 250) is namespace ${PREFIX}hI with loopback up and eth0 = 10.213.0.I/24;
# its peer end hI in ${PREFIX}br is a port of bridge br0 there. PREFIX is $HOSTS_PREFIX
# (default "sth"; tests/netns.py uses st<its pid>, so parallel runs never share a name and
# leftovers of a killed run are found by `clean`). Each prefix is its own layer-2 segment,
# so two prefixes may use the same addresses at once.
#
# Processes on a host bind or dial 10.213.0.I; traffic to a host's own address stays on that
# host (its loopback), so a host whose link is down still reaches its own router.
# This kernel has no netem: faults are link down/up (`link`), or `tc tbf` on hI for bandwidth.
set -euo pipefail

PREFIX="${HOSTS_PREFIX:-sth}"
SUBNET="10.213.0"
BR="${PREFIX}br"

die() { echo "hosts.sh: $*" >&2; exit 2; }

check() {
    [[ "$PREFIX" =~ ^[a-z][a-z0-9]{0,9}$ ]] || die "HOSTS_PREFIX: expected 1-10 of [a-z0-9] starting with a letter, got '$PREFIX'"
    command -v ip >/dev/null || die "no 'ip' command (iproute2) on PATH"
    [[ $(id -u) == 0 ]] || die "network namespaces need root (uid 0), running as uid $(id -u)"
}

host_index() {
    [[ "${1:-}" =~ ^[0-9]+$ ]] && (( $1 >= 1 && $1 <= 250 )) || die "expected a host number 1-250, got '${1:-}'"
}

namespaces() {  # this prefix's namespaces, one a line
    ip netns list | awk '{print $1}' | grep -E "^${PREFIX}(br|h[0-9]+)$" || true
}

up() {
    local n="$1" i
    host_index "$n"
    [[ -z "$(namespaces)" ]] || die "namespaces of prefix '$PREFIX' exist already (scripts/hosts.sh down first)"
    ip netns add "$BR"
    ip -n "$BR" link set lo up
    ip -n "$BR" link add br0 type bridge stp_state 0 forward_delay 0
    ip -n "$BR" link set br0 up
    for i in $(seq 1 "$n"); do
        local ns="${PREFIX}h$i"
        ip netns add "$ns"
        ip -n "$ns" link set lo up
        ip -n "$BR" link add "h$i" type veth peer name eth0 netns "$ns"
        ip -n "$BR" link set "h$i" master br0 up
        ip -n "$ns" addr add "$SUBNET.$i/24" dev eth0
        ip -n "$ns" link set eth0 up
    done
    echo "hosts up: ${PREFIX}h1..${PREFIX}h$n = $SUBNET.1..$SUBNET.$n (bridge in $BR)"
}

down() {
    local ns
    for ns in $(namespaces); do
        ip netns pids "$ns" 2>/dev/null | xargs -r kill -9 2>/dev/null || true
        ip netns del "$ns"
    done
}

clean() {  # leftovers of runs (st<PID>...) whose process is gone
    local ns pid
    for ns in $(ip netns list | awk '{print $1}' | grep -E '^st[0-9]+(br|h[0-9]+)$' || true); do
        pid="${ns#st}"; pid="${pid%%[bh]*}"
        if ! kill -0 "$pid" 2>/dev/null; then
            ip netns pids "$ns" 2>/dev/null | xargs -r kill -9 2>/dev/null || true
            ip netns del "$ns" && echo "removed $ns"
        fi
    done
}

check
cmd="${1:-}"; shift || true
case "$cmd" in
    up) up "${1:-}" ;;
    down) down ;;
    addr) host_index "${1:-}"; echo "$SUBNET.$1" ;;
    link)
        host_index "${1:-}"
        [[ "${2:-}" == up || "${2:-}" == down ]] || die "link: expected 'up' or 'down', got '${2:-}'"
        ip -n "$BR" link set "h$1" "$2" ;;
    exec) host_index "${1:-}"; i="$1"; shift; exec ip netns exec "${PREFIX}h$i" "$@" ;;
    list) namespaces ;;
    clean) clean ;;
    *) die "usage: scripts/hosts.sh up N | down | addr I | link I down|up | exec I CMD... | list | clean" ;;
esac
