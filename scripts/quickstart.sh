#!/usr/bin/env bash
# Set up (if needed), then the main job: the quick reproduction of the paper's
# OSeg experiments on both synthetic worlds, plus the foundation figures; all of it
# into results/ (the committed renders/ stay as they are).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/real-mini figures --out results/renders
.venv/bin/real-mini reproduce --quick --out results "$@"
echo "tables: results/summary.md   figures: results/renders/"
