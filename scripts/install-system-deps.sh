#!/usr/bin/env bash
# Debian packages the off-screen VTK renderer needs (Mesa EGL / OSMesa). Idempotent.
set -euo pipefail
pkgs=(libegl1 libgl1 libglx-mesa0 libgl1-mesa-dri libosmesa6 libxrender1 libxext6)
missing=()
for p in "${pkgs[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "missing Debian packages: ${missing[*]} (run as root or install them)" >&2; exit 1
  fi
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi
