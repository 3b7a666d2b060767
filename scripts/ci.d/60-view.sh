#!/usr/bin/env bash
# The live view in a real browser (tests/python/view): headless Chromium from Debian's
# packages, started by the suite and driven over the DevTools protocol (a pipe, no port),
# loads the page from `swarmctl sim --serve` with every host but loopback unresolvable and
# checks that it requests nothing else, shows the mission's vehicles and the linked state,
# greys out when the stream stops, ends a mission from its End mission action
# (`--serve-control`), replays the run; then a benchmark streams 1000 synthetic vehicles
# (`swarmctl view-demo`) and prints the frames per second drawn. Installs chromium with apt
# when it is missing (as root, or with sudo), and its pinned Python environment into a cached
# venv; runs the swarmctl binary of the workspace build. SWARMCTL_VIEW_OUT=DIR keeps the
# screenshots.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
swarmctl_env

ensure_chromium || { echo "60-view: no browser, so the view suite cannot run" >&2; exit 1; }
echo "-- $(chromium --version 2>/dev/null | tail -1)"

swarmctl_venv view

cargo_reusing "view: cargo build --workspace --bins" build --locked --workspace --bins
export SWARMCTL_BIN="$SWARMCTL_TARGET/debug/swarmctl"
[ -x "$SWARMCTL_BIN" ] || { echo "no swarmctl binary at $SWARMCTL_BIN" >&2; exit 1; }

# -s: the benchmark prints its figures. Every wait has its own limit; pytest-timeout is the
# backstop for a hung one.
run_pytest view -q -s -p no:cacheprovider --timeout 300 -rxX tests/python/view
