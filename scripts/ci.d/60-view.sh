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

if ! command -v chromium >/dev/null 2>&1; then
  echo "-- chromium is missing: apt-get install chromium (Debian's package)"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo -n"
  if ! { $sudo apt-get update -q && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium; }; then
    echo "60-view: cannot install chromium (needs root or passwordless sudo, and apt's network): apt-get install chromium" >&2
    exit 1
  fi
fi
echo "-- $(chromium --version 2>/dev/null | tail -1)"

VENV="$SWARMCTL_CACHE/venv-view"
pip_install_pinned "$VENV" tests/python/view/requirements.txt

cargo_reusing "view: cargo build --workspace --bins" build --locked --workspace --bins
export SWARMCTL_BIN="$SWARMCTL_TARGET/debug/swarmctl"
[ -x "$SWARMCTL_BIN" ] || { echo "no swarmctl binary at $SWARMCTL_BIN" >&2; exit 1; }

echo "-- pytest tests/python/view"
set +e
# -s: the benchmark prints its figures. Every wait has its own limit; pytest-timeout is the
# backstop for a hung one.
"$VENV/bin/python" -m pytest -q -s -p no:cacheprovider --timeout 300 -rxX tests/python/view
rc=$?
set -e
if [ "$rc" -ne 0 ]; then
  # 5 = no tests collected: a suite that ran nothing has failed too.
  echo "view suite failed (pytest exit $rc)" >&2
  exit 1
fi
echo "view suite passed"
