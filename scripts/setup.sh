#!/usr/bin/env bash
# Idempotent set-up: a Python >= 3.11, the Debian libraries Open3D needs, Chromium for the
# browser test, and a virtual environment in .venv with environment.txt and real-mini
# installed in editable mode. PYTHON=/path/to/python picks the interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."

MIN_PY="3.11"
py_ok() { "$1" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; }
if [ -n "${PYTHON:-}" ]; then
  if ! command -v "$PYTHON" >/dev/null; then
    echo "real-mini: PYTHON=$PYTHON is not an interpreter on this machine; install Python >= $MIN_PY (e.g. apt-get install python3) or point PYTHON at one" >&2
    exit 1
  fi
  if ! py_ok "$PYTHON"; then
    echo "real-mini: $PYTHON is Python $("$PYTHON" -c 'import platform; print(platform.python_version())' 2>/dev/null || echo '?'); real-mini needs Python >= $MIN_PY (numpy 2.4 and torch 2.13 pins); install python3.11 or newer and rerun with PYTHON=python3.11" >&2
    exit 1
  fi
  PY="$PYTHON"
else
  PY=""
  for cand in python3 python3.13 python3.12 python3.11; do
    if command -v "$cand" >/dev/null && py_ok "$cand"; then PY="$cand"; break; fi
  done
  if [ -z "$PY" ]; then
    echo "real-mini: no Python >= $MIN_PY found (python3 is $(python3 -c 'import platform; print(platform.python_version())' 2>/dev/null || echo 'missing')); install python3.11 or newer (Ubuntu 22.04: apt-get install python3.11 python3.11-venv) and rerun, or set PYTHON=/path/to/python3.11" >&2
    exit 1
  fi
fi
if [ -x .venv/bin/python ] && ! py_ok .venv/bin/python; then
  echo "real-mini: .venv was made with Python $(.venv/bin/python -c 'import platform; print(platform.python_version())'), older than $MIN_PY; delete it (rm -r .venv) and rerun" >&2
  exit 1
fi

# Open3D's libraries (import, and Vulkan on llvmpipe for headless rendering), and
# Debian's Chromium + ChromeDriver for tests/test_browser.py
DEB_PKGS="libusb-1.0-0 libgl1 libegl1 libgomp1 libvulkan1 mesa-vulkan-drivers chromium chromium-driver"
missing=""
for p in $DEB_PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO="sudo"; else SUDO="none"; fi
  if [ "$SUDO" = none ] || ! command -v apt-get >/dev/null; then
    echo "real-mini: missing system packages:$missing" >&2
    echo "  install them with your package manager (Debian/Ubuntu: apt-get install$missing)" >&2
    echo "  without libvulkan1/mesa-vulkan-drivers rendering falls back to the numpy rasteriser;" >&2
    echo "  without chromium/chromium-driver the browser test skips" >&2
  else
    echo "real-mini: installing system packages:$missing"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
  fi
fi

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

# matplotlib keeps one font list per user (~/.cache/matplotlib). One written by another
# matplotlib install can lack the fonts this one bundles (STIX, Computer Modern), and every
# log-scale axis then prints "findfont: Font family ... not found" into the notebooks.
# Such a list is removed, and matplotlib writes a new one.
.venv/bin/python - <<'PY'
import glob
import os

import matplotlib
from matplotlib import font_manager

try:
    font_manager.findfont("STIXGeneral", fallback_to_default=False)
except ValueError:
    for stale in glob.glob(os.path.join(matplotlib.get_cachedir(), "fontlist-*.json")):
        os.remove(stale)
        print(f"real-mini: removed the stale matplotlib font list {stale}")
PY
.venv/bin/python -c "import matplotlib.font_manager" >/dev/null
