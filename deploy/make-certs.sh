#!/usr/bin/env bash
# Certificates for the bus's mutual TLS (see deploy/README.md): one CA, one certificate per
# identity (its common name is what the routers' access control matches), and one router
# certificate per host, naming the host (DNS names and IP addresses) so that clients can
# verify it.
#
#   deploy/make-certs.sh OUT [--host NAME=SAN[,SAN...]]... [--days N]
#
# Writes OUT/ca.crt and OUT/ca.key (keep the key off the robots), and for each --host NAME a
# folder OUT/NAME/ to install as that host's $LFD_TLS_DIR: ca.crt, router.crt/.key (CN router,
# the given SANs plus localhost and 127.0.0.1), and a certificate and key for every identity
# (recorder, simulator, perception, segmenter, planner, executor, teleop, viewer, lfd).
# Without --host: one folder OUT/local/ for a router on this machine.
# A SAN is DNS:name or IP:address (a bare name means DNS:name). Keys are ECDSA P-256.
# Re-running keeps an existing CA (so certificates made earlier stay valid) and re-issues the rest.
set -euo pipefail

IDENTITIES=(recorder simulator perception segmenter planner executor teleop viewer lfd)

usage() { sed -n '2,16p' "$0"; exit "${1:-2}"; }
[ $# -ge 1 ] || usage
case "$1" in -h|--help) usage 0 ;; esac
OUT="$1"; shift
DAYS=825
HOSTS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --host) HOSTS+=("$2"); shift 2 ;;
    --days) DAYS="$2"; shift 2 ;;
    -h|--help) usage 0 ;;
    *) echo "make-certs.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
[ ${#HOSTS[@]} -gt 0 ] || HOSTS=("local=localhost")
command -v openssl >/dev/null || { echo "make-certs.sh: needs openssl (apt-get install openssl)" >&2; exit 1; }

mkdir -p "$OUT"
umask 077
if [ ! -f "$OUT/ca.key" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/ca.key" 2>/dev/null
  openssl req -x509 -new -key "$OUT/ca.key" -days "$DAYS" -subj "/CN=lfd bus CA" -out "$OUT/ca.crt" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
  echo "[make-certs] CA: $OUT/ca.crt" >&2
fi

issue() {  # issue DIR NAME SANS
  local dir="$1" name="$2" sans="$3" ext
  ext="$(mktemp)"
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=serverAuth,clientAuth"
    echo "subjectAltName=$sans"
  } > "$ext"
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/$name.key" 2>/dev/null
  openssl req -new -key "$dir/$name.key" -subj "/CN=$name" -out "$dir/$name.csr" 2>/dev/null
  openssl x509 -req -in "$dir/$name.csr" -CA "$OUT/ca.crt" -CAkey "$OUT/ca.key" -CAcreateserial \
    -days "$DAYS" -extfile "$ext" -out "$dir/$name.crt" 2>/dev/null
  rm -f "$dir/$name.csr" "$ext"
}

sans_of() {  # "a,IP:1.2.3.4" -> "DNS:a,IP:1.2.3.4,DNS:localhost,IP:127.0.0.1"
  local out="" item
  IFS=',' read -ra items <<< "$1"
  for item in "${items[@]}"; do
    [ -n "$item" ] || continue
    case "$item" in DNS:*|IP:*) ;; *) item="DNS:$item" ;; esac
    out="${out:+$out,}$item"
  done
  # localhost and 127.0.0.1 last, each SAN once
  echo "${out:+$out,}DNS:localhost,IP:127.0.0.1" | tr ',' '\n' | awk '!seen[$0]++' | paste -sd, -
}

for spec in "${HOSTS[@]}"; do
  host="${spec%%=*}"
  sans="${spec#*=}"
  [ "$sans" != "$spec" ] || sans="$host"
  dir="$OUT/$host"
  mkdir -p "$dir"
  cp "$OUT/ca.crt" "$dir/ca.crt"
  issue "$dir" router "$(sans_of "$sans")"
  for name in "${IDENTITIES[@]}"; do
    issue "$dir" "$name" "DNS:$name"
  done
  chmod 0644 "$dir"/*.crt
  chmod 0600 "$dir"/*.key
  echo "[make-certs] $dir: router ($(sans_of "$sans")) and ${IDENTITIES[*]}" >&2
done
