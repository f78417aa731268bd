#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite: lint, unit tests, notebooks.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check real_mini tests
.venv/bin/python -m pytest tests "$@"
# the course: every notebook executed headless (nbval), outputs checked where marked
.venv/bin/python -m pytest --nbval-lax notebooks/ -p no:cacheprovider
# the course as a static site (executed notebooks with every figure); reuses nbval's live runs
.venv/bin/python scripts/build_course.py --out build/course
