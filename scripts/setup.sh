#!/usr/bin/env bash
# Idempotent set-up: Debian libraries for Open3D, a virtual environment in .venv
# with environment.txt and real-mini installed in editable mode.
set -euo pipefail
cd "$(dirname "$0")/.."

DEB_PKGS="libusb-1.0-0 libgl1 libegl1 libgomp1 libvulkan1 mesa-vulkan-drivers"
missing=""
for p in $DEB_PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO="sudo"; else SUDO="none"; fi
  if [ "$SUDO" = none ] || ! command -v apt-get >/dev/null; then
    echo "real-mini: missing system libraries:$missing" >&2
    echo "  install them with your package manager (Debian/Ubuntu: apt-get install$missing)" >&2
    echo "  without libvulkan1/mesa-vulkan-drivers rendering falls back to the numpy rasteriser" >&2
  else
    echo "real-mini: installing system libraries:$missing"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
  fi
fi

PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.real-mini-installed
if [ ! -f "$stamp" ] || [ environment.txt -nt "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r environment.txt
  .venv/bin/python -m pip install -q --no-deps -e .
  touch "$stamp"
fi
