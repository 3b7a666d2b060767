#!/usr/bin/env bash
# The learned-policy suite: the Python bindings, the training pipeline and the Rust runtime
# on what it exports. Installs its own Python environment, then:
#   1. builds the PyO3 bindings (crates/bridging-py) with maturin and installs them;
#   2. pytest tests/python/policy: the PettingZoo parallel_api_test, the vector env, the model;
#   3. a training smoke run (a few episodes) that exports a bundle to a temp dir;
#   4. the Rust runtime on that fresh bundle: parity with its golden vectors, validation
#      errors, and an evaluation run through the Policy interface;
#   5. the same for a size-free (observation v2) smoke bundle trained on 3 and 5 agents, and
#      the swarm-size refusal (exit 3) outside that range.
# (The same Rust tests run against the shipped policies/dgn in `cargo test --workspace`.)
set -euo pipefail
cd "$(dirname "$0")/../.."

CACHE="${SWARMCTL_CACHE:-$HOME/.cache/swarmctl}"
VENV="$CACHE/venv-train"
PYTHON="${PYTHON:-python3}"
mkdir -p "$CACHE"

if [ ! -x "$VENV/bin/python" ]; then
  echo "-- creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
# Reinstall only when the pins change (torch's wheels are large).
stamp="$VENV/.requirements.sha256"
want="$(sha256sum training/requirements.txt | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "-- pip install -r training/requirements.txt"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -r training/requirements.txt
  echo "$want" > "$stamp"
fi

echo "-- building the bindings (maturin)"
wheels="$CACHE/wheels-policy"
rm -rf "$wheels"
(cd crates/bridging-py && "$VENV/bin/maturin" build --release --quiet --out "$wheels" --interpreter "$VENV/bin/python")
"$VENV/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheels"/bridging_py-*.whl

echo "-- pytest tests/python/policy"
set +e
"$VENV/bin/python" -m pytest -q tests/python/policy
rc=$?
set -e
if [ "$rc" -ne 0 ]; then
  # 5 = no tests collected: a suite that ran nothing has failed too.
  echo "pytest failed (exit $rc)" >&2
  exit 1
fi

echo "-- training smoke run + export"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
(cd training && "$VENV/bin/python" -m dgn.train --config configs/smoke.toml --seed 1 --run-dir "$tmp/run" --export "$tmp/bundle")
for f in manifest.json encoder.onnx agent.onnx golden.json; do
  [ -s "$tmp/bundle/$f" ] || { echo "smoke bundle lacks $f" >&2; exit 1; }
done

echo "-- Rust runtime on the freshly exported bundle"
# --workspace keeps cargo's feature unification identical to scripts/test-all's
# `cargo test --workspace`, so nothing is rebuilt; -p would recompile tract.
DGN_BUNDLE="$tmp/bundle" cargo test --workspace --test bundle
# The fresh bundle through the product itself: swarmctl eval loads and runs it.
swarmctl="${SWARMCTL_BIN:-${CARGO_TARGET_DIR:-$CACHE/target}/debug/swarmctl}"
[ -x "$swarmctl" ] || cargo build --quiet -p swarmctl
echo "(the smoke bundle saw 8 training episodes: a coverage near 0 % for it below is expected;"
echo " this checks that an exported bundle loads and runs, not that it learned)"
"$swarmctl" eval --episodes 5 --policy "$tmp/bundle" --policy heuristic

echo "-- size-free (observation v2) smoke run over two swarm sizes, with domain randomization"
(cd training && "$VENV/bin/python" -m dgn.train --config configs/smoke-sizes.toml --seed 1 --run-dir "$tmp/run-v2" --export "$tmp/bundle-v2")
DGN_BUNDLE="$tmp/bundle-v2" cargo test --workspace --test bundle
"$swarmctl" eval --episodes 3 --agents 5 --policy "$tmp/bundle-v2" --policy heuristic
# Outside the bundle's trained sizes (3-5): refused with exit 3, unless --allow-untrained-size.
set +e
"$swarmctl" eval --episodes 1 --agents 6 --policy "$tmp/bundle-v2" 2>"$tmp/refused.txt"
rc=$?
set -e
[ "$rc" -eq 3 ] && grep -q -- "--allow-untrained-size" "$tmp/refused.txt" || { echo "untrained size not refused (exit $rc)" >&2; cat "$tmp/refused.txt" >&2; exit 1; }
"$swarmctl" eval --episodes 1 --agents 6 --policy "$tmp/bundle-v2" --allow-untrained-size >/dev/null
echo "policy suite passed"
