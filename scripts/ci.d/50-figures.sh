#!/usr/bin/env bash
# The figures rendered as a person sees them (tests/python/figures): the trajectory.svg of a
# `swarmctl sim` run and the SVGs of `swarmctl eval --plots`, rendered to PNG with CairoSVG
# and checked for the caption (the report's coverage, outside the clipped map), every label on
# the canvas and drawn, and no empty part of the canvas. Needs the system's Cairo (libcairo2;
# on Debian: apt-get install libcairo2). Installs its pinned Python environment into a cached
# venv, reinstalled only when the pins change; runs the swarmctl binary of the workspace build.
# SWARMCTL_FIGURES_OUT=DIR keeps the rendered PNGs.
set -euo pipefail
cd "$(dirname "$0")/../.."
# shellcheck source=scripts/lib.sh
. scripts/lib.sh
swarmctl_env

swarmctl_venv figures
if ! "$VENV/bin/python" -c 'import cairosvg' 2>/dev/null; then
  echo "50-figures: CairoSVG cannot load the system's Cairo library (Debian: apt-get install libcairo2)" >&2
  exit 1
fi

cargo_reusing "figures: cargo build --workspace --bins" build --locked --workspace --bins
export SWARMCTL_BIN="$SWARMCTL_TARGET/debug/swarmctl"

run_pytest figures -q -p no:cacheprovider tests/python/figures
