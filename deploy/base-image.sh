#!/usr/bin/env bash
# A local base image for deploy/Dockerfile, for machines that reach Debian's mirror but no
# image registry: Debian 12 (bookworm, minbase) with python3, python3-venv and ca-certificates,
# made with debootstrap and imported with `docker import`.
#
#   sudo bash deploy/base-image.sh [TAG]        # default TAG: lfd-base:bookworm
#   docker build --build-arg BASE=lfd-base:bookworm -f deploy/Dockerfile -t lfd:latest .
#
# The host's extra CA certificates (/usr/local/share/ca-certificates/*.crt) are copied in when
# there are any, and pip and Python's ssl are pointed at the system bundle (pip's own ignores
# them): a proxy that re-signs HTTPS then works inside the image as it does outside.
# Needs root, debootstrap and a running Docker engine. Environment: DEBIAN_MIRROR (default
# http://deb.debian.org/debian). Takes 1-2 minutes; every step says what it does on stderr.
set -euo pipefail

TAG="${1:-lfd-base:bookworm}"
MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
SECURITY_MIRROR="${DEBIAN_SECURITY_MIRROR:-http://deb.debian.org/debian-security}"
SUITE=bookworm

say() { echo "[base-image] $*" >&2; }
die() { echo "[base-image] error: $*" >&2; exit 1; }

[ "$(id -u)" -eq 0 ] || die "debootstrap needs root (run with sudo)"
command -v debootstrap >/dev/null || die "no debootstrap (apt-get install debootstrap)"
command -v docker >/dev/null || die "no docker client"
docker info >/dev/null 2>&1 || die "no Docker engine answers (start dockerd)"

root="$(mktemp -d /tmp/lfd-base.XXXXXX)"
cleanup() { rm -rf "$root"; }
trap cleanup EXIT

say "debootstrap $SUITE (minbase + python3, python3-venv, ca-certificates) from $MIRROR"
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates "$SUITE" "$root" "$MIRROR" >&2

extra=(/usr/local/share/ca-certificates/*.crt)
if [ -e "${extra[0]}" ]; then
  say "adding the host's extra CA certificates: ${extra[*]##*/}"
  cp "${extra[@]}" "$root/usr/local/share/ca-certificates/"
  chroot "$root" update-ca-certificates >&2
fi

say "trimming apt lists, caches, documentation and locales"
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin "$root"/var/cache/apt/archives/*.deb \
  "$root"/usr/share/doc/* "$root"/usr/share/man/* "$root"/usr/share/info/* "$root"/var/log/*.log
find "$root/usr/share/locale" -mindepth 1 -maxdepth 1 ! -name 'en*' -exec rm -rf {} + 2>/dev/null || true
# the mirror debootstrap used; setup.sh adds bookworm-backports for Mesa
echo "deb $MIRROR $SUITE main" > "$root/etc/apt/sources.list"
echo "deb $MIRROR $SUITE-updates main" >> "$root/etc/apt/sources.list"
echo "deb $SECURITY_MIRROR $SUITE-security main" >> "$root/etc/apt/sources.list"

say "docker import -> $TAG"
tar -C "$root" --numeric-owner -c . | docker import \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'ENV LANG=C.UTF-8' \
  --change 'ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt' \
  --change 'ENV REQUESTS_CA_BUNDLE=/etc/ssl/certs/ca-certificates.crt' \
  --change 'ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt' \
  --change 'CMD ["bash"]' \
  - "$TAG" >&2
say "ready: $TAG ($(docker image inspect -f '{{.Size}}' "$TAG" | awk '{printf "%.0f MB", $1 / 1e6}'))"
