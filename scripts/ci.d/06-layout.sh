#!/usr/bin/env bash
# The README's layout table matches the tree (scripts/layout-table): every path it names
# exists, every module of src/ is in it. First the script's own tests (tests/python/layout).
# Python 3 standard library only: no venv, no build.
set -euo pipefail
cd "$(dirname "$0")/../.."

echo "-- scripts/layout-table's own tests"
python3 -m unittest discover -s tests/python/layout
echo "-- README.md's layout table"
scripts/layout-table README.md src
echo "layout suite passed"
