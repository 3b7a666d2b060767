#!/usr/bin/env bash
# The bundled SITL seen from real ground-station tools (tests/python/sitl): pymavlink and
# MAVProxy, pinned in tests/python/sitl/requirements.txt, connect to swarm-sitl vehicles over
# UDP and TCP and check their heartbeats and sysids, GUIDED arm/takeoff/position and velocity
# targets, ArduCopter's refusal results, parameters, the GCS failsafe, faults and mission
# files. The SITL's Rust tests run with the workspace (`cargo test --workspace`).
# Installs its Python environment into a cached venv, reinstalled only when the pins change.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
swarmctl_env

swarmctl_venv sitl

# The workspace build's binary (with -p, cargo would resolve other features and recompile).
cargo_reusing "sitl: cargo build --workspace --bins" build --locked --workspace --bins
export SWARM_SITL_BIN="$SWARMCTL_TARGET/debug/swarm-sitl"
[ -x "$SWARM_SITL_BIN" ] || { echo "no swarm-sitl binary at $SWARM_SITL_BIN" >&2; exit 1; }

run_pytest sitl -q tests/python/sitl
