#!/usr/bin/env bash
# Generate an example PKI for a locked-down swarmtrack bus (zenoh over TLS / mutual TLS).
#
#   deploy/gen-certs.sh [-o DIR] [-n N_AGENTS] [-s SAN[,SAN...]] [-d DAYS] [-c NAME]...
#
#   -o DIR    where to write the files (default: deploy/certs; it is git-ignored)
#   -n N      issue client certificates agent-0 .. agent-(N-1) (default: 4)
#   -s SANS   the router's subjectAltNames, comma separated: DNS names and IPs the clients
#             dial (default: router,localhost,127.0.0.1). Add the router host's name/IP
#             when roles run on other machines, e.g. -s router,host-a.lan,10.0.0.5
#   -d DAYS   validity in days (default: 365)
#   -c NAME   issue one more client certificate with common name NAME (repeatable)
#
# Writes, in DIR:
#   ca.pem, ca-key.pem                the certificate authority (keep ca-key.pem offline)
#   router.pem, router-key.pem        the router's server certificate (CN=router)
#   NAME.pem, NAME-key.pem            one client certificate per role identity, CN=NAME:
#                                     coordinator, worldsim, agent-0 .. agent-(N-1)
# The client common names are exactly the identities deploy/gen_acl.py --auth cert
# matches with `cert_common_names`, so a certificate is a role.
#
# Keys are EC P-256 in PKCS#8 PEM, certificates X.509 v3 with the key usages rustls
# (zenoh's TLS) insists on. Nothing here is committed: regenerate per deployment.
set -euo pipefail

out="deploy/certs"
n_agents=4
sans="router,localhost,127.0.0.1"
days=365
extra_clients=()

usage() { sed -n '2,24p' "$0" | sed 's/^# \{0,1\}//'; }

while getopts ":o:n:s:d:c:h" opt; do
  case "$opt" in
    o) out="$OPTARG" ;;
    n) n_agents="$OPTARG" ;;
    s) sans="$OPTARG" ;;
    d) days="$OPTARG" ;;
    c) extra_clients+=("$OPTARG") ;;
    h) usage; exit 0 ;;
    :) echo "gen-certs.sh: -$OPTARG needs a value" >&2; exit 2 ;;
    *) echo "gen-certs.sh: unknown option -$OPTARG (try -h)" >&2; exit 2 ;;
  esac
done

command -v openssl >/dev/null || { echo "gen-certs.sh: openssl not found" >&2; exit 1; }
[[ "$n_agents" =~ ^[0-9]+$ ]] || { echo "gen-certs.sh: -n wants a count, got '$n_agents'" >&2; exit 2; }

mkdir -p "$out"
umask 077
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

newkey() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# --- certificate authority -------------------------------------------------------------
newkey "$out/ca-key.pem"
openssl req -x509 -new -key "$out/ca-key.pem" -sha256 -days "$days" \
  -subj "/O=swarmtrack/CN=swarmtrack example CA" \
  -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
  -addext "keyUsage=critical,keyCertSign,cRLSign" \
  -addext "subjectKeyIdentifier=hash" \
  -out "$out/ca.pem"

# sign NAME EXTFILE: a CSR for CN=NAME signed by the CA with the given v3 extensions
sign() {
  local name="$1" ext="$2"
  newkey "$out/$name-key.pem"
  openssl req -new -key "$out/$name-key.pem" -subj "/O=swarmtrack/CN=$name" -out "$tmp/$name.csr"
  openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" \
    -CAcreateserial -CAserial "$tmp/ca.srl" -days "$days" -sha256 \
    -extfile "$ext" -out "$out/$name.pem" 2>/dev/null
}

# --- router (server) certificate ---------------------------------------------------------
alt=""
IFS=',' read -r -a san_list <<<"$sans"
for s in "${san_list[@]}"; do
  [[ -z "$s" ]] && continue
  if [[ "$s" =~ ^[0-9.]+$ || "$s" == *:* ]]; then alt+="IP:$s,"; else alt+="DNS:$s,"; fi
done
cat >"$tmp/server.ext" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=${alt%,}
authorityKeyIdentifier=keyid
subjectKeyIdentifier=hash
EOF
sign router "$tmp/server.ext"

# --- client certificates: one per role identity ----------------------------------------
cat >"$tmp/client.ext" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=clientAuth
authorityKeyIdentifier=keyid
subjectKeyIdentifier=hash
EOF
clients=(coordinator worldsim)
for ((i = 0; i < n_agents; i++)); do clients+=("agent-$i"); done
clients+=("${extra_clients[@]+"${extra_clients[@]}"}")
for c in "${clients[@]}"; do
  [[ "$c" =~ ^[A-Za-z0-9._-]+$ ]] || { echo "gen-certs.sh: bad client name '$c'" >&2; exit 2; }
  # client certs also carry the name as a DNS SAN: some verifiers want a SAN on every leaf
  cp "$tmp/client.ext" "$tmp/$c.ext"
  echo "subjectAltName=DNS:$c" >>"$tmp/$c.ext"
  sign "$c" "$tmp/$c.ext"
done

chmod 0644 "$out"/*.pem
chmod 0600 "$out"/*-key.pem
echo "gen-certs.sh: wrote CA, router (SAN ${alt%,}) and ${#clients[@]} client certificates to $out" >&2
