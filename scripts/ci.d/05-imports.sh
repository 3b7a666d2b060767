#!/usr/bin/env bash
# No import cycles between the top-level modules of a crate's src/ or of the training package
# (scripts/import-cycles: a cycle is printed with the line behind each of its links, and fails
# the suite). First the script's own tests (tests/python/imports), then every crate that has
# no cycle, and training/dgn. Python 3 standard library only: no venv, no build.
#
# The SITL's sitl/src still has a cycle (config -> mesh -> world -> config): its report is
# printed but does not fail the suite, unless SWARMCTL_IMPORTS_STRICT=1 (for whoever takes it
# apart). swarmctl's own src/ has none since the hub refactor and is gated.
set -euo pipefail
cd "$(dirname "$0")/../.."

echo "-- scripts/import-cycles' own tests"
python3 -m unittest discover -s tests/python/imports

echo "-- import cycles (gated)"
for src in src crates/bridging/src crates/bridging-py/src crates/dgn-runtime/src crates/mav-signing/src crates/mesh/src crates/mission/src; do
  scripts/import-cycles rust "$src"
done
scripts/import-cycles python training/dgn

echo "-- import cycles (reported, not gated unless SWARMCTL_IMPORTS_STRICT=1)"
for src in sitl/src; do
  if [ "${SWARMCTL_IMPORTS_STRICT:-0}" = 1 ]; then
    scripts/import-cycles rust "$src"
  else
    scripts/import-cycles rust "$src" || echo "($src: known cycles, not gated yet)"
  fi
done
echo "imports suite passed"
