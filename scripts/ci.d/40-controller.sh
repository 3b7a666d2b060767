#!/usr/bin/env bash
# The controller harness (issue 4): pymavlink plays the vehicles and checks `swarmctl fly` on
# the wire, over loopback only. Installs its own Python environment, builds swarmctl, then
# runs pytest tests/python/controller with SWARMCTL_BIN pointing at the fresh binary.
set -euo pipefail
cd "$(dirname "$0")/../.."

CACHE="${SWARMCTL_CACHE:-$HOME/.cache/swarmctl}"
VENV="$CACHE/venv-controller"
PYTHON="${PYTHON:-python3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$CACHE/target}"
mkdir -p "$CACHE"

if ! command -v cargo >/dev/null 2>&1; then
  # shellcheck disable=SC1091
  [ -f "$HOME/.cargo/env" ] && . "$HOME/.cargo/env"
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "-- creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
# Reinstall only when the pins change.
req=tests/python/controller/requirements.txt
stamp="$VENV/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "-- pip install -r $req"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -r "$req"
  echo "$want" > "$stamp"
fi

echo "-- cargo build -p swarmctl"
cargo build -p swarmctl
export SWARMCTL_BIN="$CARGO_TARGET_DIR/debug/swarmctl"
[ -x "$SWARMCTL_BIN" ] || { echo "no swarmctl binary at $SWARMCTL_BIN" >&2; exit 1; }

echo "-- pytest tests/python/controller"
set +e
# Every test has its own waits with timeouts; pytest-timeout is the backstop for a hung one.
"$VENV/bin/python" -m pytest -q -p no:cacheprovider --timeout 300 -rxX tests/python/controller
rc=$?
set -e
if [ "$rc" -ne 0 ]; then
  # 5 = no tests collected: a suite that ran nothing has failed too.
  echo "controller suite failed (pytest exit $rc)" >&2
  exit 1
fi
echo "controller suite passed"
