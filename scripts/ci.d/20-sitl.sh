#!/usr/bin/env bash
# The bundled SITL's Python harness: pymavlink and MAVProxy (from PyPI) fly swarm-sitl
# vehicles (tests/python/sitl). Installs what it needs itself into a cached venv; safe to run
# again. The Rust tests of the SITL run with the workspace (`cargo test --workspace`).
set -euo pipefail
cd "$(dirname "$0")/../.."

CACHE="${SWARMCTL_CACHE:-$HOME/.cache/swarmctl}"
VENV="$CACHE/venv-sitl"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$CACHE/target}"
if ! command -v cargo >/dev/null 2>&1; then
  # shellcheck disable=SC1091
  [ -f "$HOME/.cargo/env" ] && . "$HOME/.cargo/env"
fi

if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
# pip is quick when everything is already there.
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check pymavlink MAVProxy pytest

cargo build --locked -p swarm-sitl --bin swarm-sitl
export SWARM_SITL_BIN="$CARGO_TARGET_DIR/debug/swarm-sitl"

set +e
"$VENV/bin/python" -m pytest -q tests/python/sitl
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "20-sitl: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit "$rc"
