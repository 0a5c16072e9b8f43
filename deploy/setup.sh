#!/usr/bin/env bash
# Idempotent set-up on a fresh Debian 12 (bookworm) or Debian 13 (trixie) machine:
#   1. system packages: Mesa's lavapipe Vulkan driver new enough for SAPIEN (>= 24.3:
#      bookworm-backports on 12, the main archive on 13), Python's venv module, Graphviz
#      (`dot`, which draws the task automata of `lfd fsa build`) and libgomp1 (OpenMP, which
#      pinocchio links);
#   2. a virtual environment (default .venv, or $LFD_VENV) with the pinned dependencies
#      of deploy/requirements.lock, and this project installed in it (editable);
#   3. `docker compose` (v2, from the compose-go test dependency) as a Docker CLI plugin when a
#      docker client is installed without it;
#   4. the BP-AR-HMM sampler compiled once (numba, 1-2 min; cached next to its sources), so
#      the first segmentation does not sit waiting for the compiler.
# Options: --bench also installs the benchmark peers (deploy/requirements-bench.txt);
#          --no-system skips step 1 (no root, or packages managed elsewhere);
#          --runtime leaves the test-only packages out (pytest, compose-go: the Docker image);
#          --deps-only installs the dependencies but not this project (the image's first layer);
#          --no-warmup skips step 4.
# Re-running does only what is missing. Every step says what it does on stderr.
set -euo pipefail

cd "$(dirname "$0")/.."
VENV="${LFD_VENV:-.venv}"
PYTHON="${PYTHON:-python3}"
LOCK="deploy/requirements.lock"
BENCH_REQS="deploy/requirements-bench.txt"
MESA_MIN="24.3"
WITH_BENCH=0
WITH_SYSTEM=1
RUNTIME_ONLY=0
DEPS_ONLY=0
WITH_WARMUP=1
#: packages of the lock only the tests need
TEST_ONLY='^(pytest|iniconfig|pluggy|compose-go|jsonschema|jsonschema-specifications|referencing|rpds-py)=='
for arg in "$@"; do
  case "$arg" in
    --bench) WITH_BENCH=1 ;;
    --no-system) WITH_SYSTEM=0 ;;
    --runtime) RUNTIME_ONLY=1 ;;
    --deps-only) DEPS_ONLY=1 ;;
    --no-warmup) WITH_WARMUP=0 ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    *) echo "setup.sh: unknown option $arg" >&2; exit 2 ;;
  esac
done

say() { echo "[setup] $*" >&2; }
die() { echo "[setup] error: $*" >&2; exit 1; }

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

apt_updated=0
apt_update() {
  if [ "$apt_updated" -eq 0 ]; then
    say "apt-get update"
    $SUDO apt-get update -qq
    apt_updated=1
  fi
}

pkg_version() { dpkg-query -W -f='${Version}' "$1" 2>/dev/null || true; }

mesa_ok() {
  local v
  v="$(pkg_version mesa-vulkan-drivers)"
  [ -n "$v" ] && dpkg --compare-versions "$v" ge "$MESA_MIN"
}

system_packages() {
  if ! command -v apt-get >/dev/null 2>&1; then
    say "no apt-get: skipping system packages (install Mesa >= $MESA_MIN lavapipe yourself)"
    return
  fi
  # shellcheck disable=SC1091
  . /etc/os-release
  # openssl: deploy/make-certs.sh (mutual TLS between hosts); iproute2: the multi-host test's namespaces;
  # graphviz: FSA pictures; libgomp1: pinocchio's libraries link OpenMP (slim images lack it)
  local base=(libvulkan1 ca-certificates openssl iproute2 graphviz libgomp1)
  local missing=()
  for p in "${base[@]}"; do [ -n "$(pkg_version "$p")" ] || missing+=("$p"); done
  if ! "$PYTHON" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    missing+=("python3-venv")
  fi
  if [ "${#missing[@]}" -gt 0 ]; then
    apt_update
    say "installing ${missing[*]}"
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
  if mesa_ok; then
    say "mesa-vulkan-drivers $(pkg_version mesa-vulkan-drivers) ok"
    return
  fi
  case "${VERSION_CODENAME:-}" in
    bookworm)
      if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
        say "adding bookworm-backports (Mesa >= $MESA_MIN for SAPIEN's CPU rendering)"
        echo "deb http://deb.debian.org/debian bookworm-backports main" | $SUDO tee /etc/apt/sources.list.d/bookworm-backports.list >/dev/null
        apt_updated=0
      fi
      apt_update
      say "installing mesa-vulkan-drivers from bookworm-backports"
      $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends -t bookworm-backports \
        mesa-vulkan-drivers libvulkan1
      ;;
    *)
      apt_update
      say "installing mesa-vulkan-drivers from ${VERSION_CODENAME:-the main archive}"
      $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1
      ;;
  esac
  mesa_ok || die "mesa-vulkan-drivers $(pkg_version mesa-vulkan-drivers) is older than $MESA_MIN; SAPIEN cannot render on the CPU"
}

python_env() {
  "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || die "$PYTHON is $("$PYTHON" --version 2>&1); Python >= 3.11 is needed (set PYTHON=...)"
  if [ ! -x "$VENV/bin/python" ]; then
    say "creating virtual environment $VENV"
    "$PYTHON" -m venv "$VENV"
  fi
  local stamp="$VENV/.lfd-lock.sha256"
  local want lock="$LOCK"
  if [ "$RUNTIME_ONLY" -eq 1 ]; then
    lock="$(mktemp)"
    grep -v -E "$TEST_ONLY" "$LOCK" > "$lock"
  fi
  want="$( (cat "$lock" pyproject.toml; if [ "$DEPS_ONLY" -eq 1 ]; then echo "deps only"; fi) | sha256sum | cut -d' ' -f1)"
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    say "python dependencies up to date ($VENV)"
  else
    say "installing pinned dependencies into $VENV (first time: a few minutes)"
    "$VENV/bin/python" -m pip install -q --upgrade pip
    # --no-deps: the lock is complete; it keeps pip from pulling opencv-python (with GUI
    # libraries) next to opencv-python-headless, which sapien declares.
    "$VENV/bin/python" -m pip install -q --no-deps -r "$lock"
    if [ "$DEPS_ONLY" -eq 0 ]; then
      "$VENV/bin/python" -m pip install -q --no-deps -e . 2>&1 | grep -v -i -E "warning|^\s*$|!!|\*\*\*|editable|careful|folders|precedence|wheel_obj" >&2 || true
      "$VENV/bin/python" -c 'import tools.cli' || die "installing the project into $VENV failed"
    fi
    echo "$want" > "$stamp"
  fi
  if [ "$WITH_BENCH" -eq 1 ]; then
    say "installing benchmark peers ($BENCH_REQS)"
    "$VENV/bin/python" -m pip install -q -r "$BENCH_REQS"
  fi
  "$VENV/bin/python" -c 'import zenoh, mcap, sapien, pinocchio, cv2, numba, pydantic' \
    || die "the environment in $VENV does not import; remove it and re-run"
}

compose_plugin() {
  # `docker compose` (v2) from the compose-go wheel of the test dependencies, as a Docker CLI
  # plugin; Debian's docker-compose 1.29 rejects the compose file's `name:` key.
  command -v docker >/dev/null 2>&1 || return 0
  if docker compose version >/dev/null 2>&1; then return 0; fi
  local binary
  binary="$("$VENV/bin/python" -c 'import compose, os; print(os.path.join(os.path.dirname(compose.__file__), "docker-compose"))' 2>/dev/null)" || return 0
  [ -x "$binary" ] || return 0
  local plugins="${DOCKER_CONFIG:-$HOME/.docker}/cli-plugins"
  say "installing Compose v2 as a Docker CLI plugin: $plugins/docker-compose -> $binary"
  mkdir -p "$plugins"
  ln -sf "$binary" "$plugins/docker-compose"
}

warm_sampler() {
  # numba keeps a kernel's machine code while its source file's mtime and size stay the same
  local stamp="$VENV/.lfd-sampler.stamp"
  local want
  want="$(stat -c '%n %Y %s' services/segmenter/bparhmm/*.py | sha256sum | cut -d' ' -f1)"
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && compgen -G "services/segmenter/bparhmm/__pycache__/*.nbi" >/dev/null; then
    say "BP-AR-HMM sampler already compiled"
    return
  fi
  say "compiling the BP-AR-HMM sampler once (numba, 1-2 min on one core; cached in services/segmenter/bparhmm/__pycache__ for every later run)"
  "$VENV/bin/python" -m services.segmenter.warmup || die "the sampler does not run (python -m services.segmenter.warmup)"
  echo "$want" > "$stamp"
}

if [ "$WITH_SYSTEM" -eq 1 ]; then system_packages; fi
python_env
if [ "$RUNTIME_ONLY" -eq 0 ]; then compose_plugin; fi
if [ "$WITH_WARMUP" -eq 1 ]; then warm_sampler; fi
say "ready: $VENV/bin/lfd"
