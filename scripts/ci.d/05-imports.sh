#!/usr/bin/env bash
# No import cycles between the top-level modules of a crate's src/ or of the training package
# (scripts/import-cycles: a cycle is printed with the line behind each of its links, and fails
# the suite). First the script's own tests (tests/python/imports), then every crate of the
# workspace (swarmctl's src/, crates/*, the SITL's sitl/src) and training/dgn, all gated.
# Python 3 standard library only: no venv, no build.
set -euo pipefail
cd "$(dirname "$0")/../.."

echo "-- scripts/import-cycles' own tests"
python3 -m unittest discover -s tests/python/imports

echo "-- import cycles (gated)"
for src in src crates/bridging/src crates/bridging-py/src crates/dgn-runtime/src crates/mav-signing/src crates/mesh/src crates/mission/src sitl/src; do
  scripts/import-cycles rust "$src"
done
scripts/import-cycles python training/dgn

echo "imports suite passed"
