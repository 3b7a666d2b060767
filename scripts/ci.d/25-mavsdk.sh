#!/usr/bin/env bash
# A reference peer from PX4's own world (tests/python/mavsdk): MAVSDK, PX4's SDK (PyPI
# `mavsdk`, pinned in tests/python/mavsdk/requirements.txt, with the `mavsdk_server` it ships),
# flies `swarm-sitl --autopilot px4` through its own API: connect, health, arm, takeoff,
# OFFBOARD position setpoints, stop, land; PX4's parameters; an arming refusal while the
# estimator warms up. If MAVSDK cannot fly it, the SITL's PX4 personality is wrong.
# Installs its Python environment into a cached venv, reinstalled only when the pins change.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
swarmctl_env

swarmctl_venv mavsdk

# The workspace build's binary (with -p, cargo would resolve other features and recompile).
cargo_reusing "mavsdk: cargo build --workspace --bins" build --locked --workspace --bins
export SWARM_SITL_BIN="$SWARMCTL_TARGET/debug/swarm-sitl"
[ -x "$SWARM_SITL_BIN" ] || { echo "no swarm-sitl binary at $SWARM_SITL_BIN" >&2; exit 1; }

run_pytest mavsdk -q tests/python/mavsdk
