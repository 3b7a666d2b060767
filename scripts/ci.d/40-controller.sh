#!/usr/bin/env bash
# `swarmctl fly` on the wire (tests/python/controller): pymavlink plays the vehicles over
# loopback and checks the GCS heartbeat, GUIDED/arm/takeoff sequence, position targets (frame,
# type mask, geofence, 2 Hz re-sends), COMMAND_ACK retries, shared udpin ports, MAVLink 1 and 2,
# signing, refusals with their exit codes, stops (signal, --max-duration, silent vehicles) and
# the run directory. Installs its pinned Python environment into a cached venv, reinstalled
# only when the pins change; runs the swarmctl binary of the workspace build.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
swarmctl_env

swarmctl_venv controller

# The workspace build's binary (with -p, cargo would resolve other features and recompile).
cargo_reusing "controller: cargo build --workspace --bins" build --locked --workspace --bins
export SWARMCTL_BIN="$SWARMCTL_TARGET/debug/swarmctl"
[ -x "$SWARMCTL_BIN" ] || { echo "no swarmctl binary at $SWARMCTL_BIN" >&2; exit 1; }

# Every test has its own waits with timeouts; pytest-timeout is the backstop for a hung one.
run_pytest controller -q -p no:cacheprovider --timeout 300 -rxX tests/python/controller
