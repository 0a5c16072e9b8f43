#!/usr/bin/env bash
# Removes from the Docker image what no service runs (deploy/Dockerfile calls it after
# deploy/setup.sh --runtime, in the same layer):
#   - the native Rerun viewer binary (rerun_cli): the viewer service only logs, through the SDK;
#     a person opens the .rrd on their own machine (`rerun FILE.rrd`);
#   - headers, static libraries, CMake and pkg-config files of the C++ wheels (pinocchio, coal,
#     boost, eigenpy: cmeel.prefix), and their libraries' second and third copies (one per
#     soname: linked to the first instead);
#   - every robot of example-robot-data but the PR2;
#   - Vulkan drivers for GPUs: the image renders on the CPU (Mesa's lavapipe).
# Usage: bash deploy/image-prune.sh VENV
set -euo pipefail

VENV="${1:?usage: image-prune.sh VENV}"
say() { echo "[image-prune] $*" >&2; }
site="$(echo "$VENV"/lib/python3*/site-packages)"
[ -d "$site" ] || { echo "[image-prune] error: no site-packages under $VENV" >&2; exit 1; }
before="$(du -sm "$VENV" | cut -f1)"

say "the native viewer binary (rerun_cli)"
rm -rf "$site"/rerun_cli "$VENV"/bin/rerun

prefix="$site/cmeel.prefix"
if [ -d "$prefix" ]; then
  say "headers, static libraries, CMake and pkg-config files of the C++ wheels"
  rm -rf "$prefix"/include "$prefix"/share/cmake "$prefix"/share/doc "$prefix"/lib/cmake "$prefix"/lib/pkgconfig \
    "$prefix"/lib64/cmake "$prefix"/lib64/pkgconfig
  find "$prefix" -name '*.a' -delete
  say "shared libraries copied under each soname (wheels hold no symlinks): links to one copy"
  # per group of identical files, keep the longest name (libx.so.6.0.5) and link the others to it
  (cd "$prefix/lib" && md5sum lib*.so* 2>/dev/null | sort | awk '
      function flush() { for (i = 1; i <= n; i++) if (names[i] != keep) printf "%s %s\n", keep, names[i]; n = 0 }
      $1 != last { flush(); keep = "" }
      { names[++n] = $2; if (length($2) > length(keep)) keep = $2; last = $1 }
      END { flush() }' |
    while read -r keep dup; do
      [ -f "$keep" ] && [ ! -L "$keep" ] && ln -sf "$keep" "$dup"
    done)
  robots="$prefix/share/example-robot-data/robots"
  if [ -d "$robots/pr2_description" ]; then
    say "every example-robot-data robot but the PR2"
    find "$robots" -mindepth 1 -maxdepth 1 ! -name pr2_description -exec rm -rf {} +
  fi
fi

drivers=/usr/lib/x86_64-linux-gnu
icd=/usr/share/vulkan/icd.d
if [ -f "$drivers/libvulkan_lvp.so" ]; then
  say "GPU Vulkan drivers (lavapipe, the CPU one, stays)"
  for name in radeon intel intel_hasvk nouveau virtio gfxstream asahi broadcom freedreno panfrost powervr_mesa; do
    rm -f "$drivers/libvulkan_$name.so" "$icd/${name}_icd.json" "$icd/${name}_vk_icd.json" "$icd/${name}_icd".*.json
  done
fi

after="$(du -sm "$VENV" | cut -f1)"
say "$VENV: $before MB -> $after MB"
