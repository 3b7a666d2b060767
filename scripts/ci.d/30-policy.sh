#!/usr/bin/env bash
# The learned policy end to end. Installs its pinned Python environment (PyTorch and
# training/requirements.txt) into a cached venv, reinstalled only when the pins change; then:
#   1. builds the PyO3 bindings (crates/bridging-py) with maturin, in the dev profile and the
#      target directory of the workspace build, so only the bindings themselves and PyO3 are
#      compiled, and installs the wheel;
#   2. pytest tests/python/policy: the PettingZoo parallel_api_test, the vector env, the model;
#   3. a training smoke run (a few episodes) that exports a bundle to a temp dir;
#   4. the Rust runtime on that fresh bundle: parity with its golden vectors, validation
#      errors, and an evaluation run through the Policy interface and `swarmctl eval`;
#   5. the same for a size-free (observation v2) smoke bundle trained on 3 and 5 agents, and
#      the swarm-size refusal (exit 3) outside that range;
#   6. the same for a bundle of the imitation trainer (dgn.imitate), with message ages
#      (configs/smoke-aged.toml: the encoder's age input, parity at every age).
# (The same Rust tests run against the shipped policies/dgn in `cargo test --workspace`.)
# `scripts/test-all --no-training` skips this suite.
set -euo pipefail
cd "$(dirname "$0")/../.."

# shellcheck source=scripts/lib.sh
. scripts/lib.sh
swarmctl_env
# Reinstalled only when the pins change (torch's wheels are large: pip shows what it downloads).
swarmctl_venv train

echo "-- building the bindings (maturin, dev profile)"
wheels="$SWARMCTL_CACHE/wheels-policy"
rm -rf "$wheels"
log="$(mktemp)"
# The dev profile's dependencies are optimized ([profile.dev.package."*"] in Cargo.toml) and
# already built by the workspace build; a release build would compile them all again.
(cd crates/bridging-py && "$VENV/bin/maturin" build --profile dev --locked --out "$wheels" --interpreter "$VENV/bin/python") 2>&1 | tee "$log"
check_reused "policy: maturin build" "$log" bridging-py
rm -f "$log"
"$VENV/bin/pip" install --disable-pip-version-check --force-reinstall --no-deps "$wheels"/bridging_py-*.whl

run_pytest "policy (tests/python/policy)" -q tests/python/policy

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
DGN_BUNDLE="$tmp/bundle" cargo_reusing "policy: cargo test --test bundle" test --locked --workspace --test bundle --no-run
DGN_BUNDLE="$tmp/bundle" cargo test --locked --workspace --test bundle
# The fresh bundle through the product itself: swarmctl eval loads and runs it.
cargo_reusing "policy: cargo build --workspace --bins" build --locked --workspace --bins
swarmctl="$SWARMCTL_TARGET/debug/swarmctl"
echo "(the smoke bundle saw 8 training episodes: a coverage near 0 % for it below is expected;"
echo " this checks that an exported bundle loads and runs, not that it learned)"
"$swarmctl" eval --episodes 5 --policy "$tmp/bundle" --policy heuristic

echo "-- size-free (observation v2) smoke run over two swarm sizes, with domain randomization"
(cd training && "$VENV/bin/python" -m dgn.train --config configs/smoke-sizes.toml --seed 1 --run-dir "$tmp/run-v2" --export "$tmp/bundle-v2")
DGN_BUNDLE="$tmp/bundle-v2" cargo test --locked --workspace --test bundle
"$swarmctl" eval --episodes 3 --agents 5 --policy "$tmp/bundle-v2" --policy heuristic
# Outside the bundle's trained sizes (3-5): refused with exit 3, unless --allow-untrained-size.
set +e
"$swarmctl" eval --episodes 1 --agents 6 --policy "$tmp/bundle-v2" 2>"$tmp/refused.txt"
rc=$?
set -e
[ "$rc" -eq 3 ] && grep -q -- "--allow-untrained-size" "$tmp/refused.txt" || { echo "untrained size not refused (exit $rc)" >&2; cat "$tmp/refused.txt" >&2; exit 1; }
"$swarmctl" eval --episodes 1 --agents 6 --policy "$tmp/bundle-v2" --allow-untrained-size >/dev/null

echo "-- imitation (DAgger on the centralized heuristic, python -m dgn.imitate) smoke run + export, with message ages"
(cd training && "$VENV/bin/python" -m dgn.imitate --config configs/smoke-aged.toml --seed 1 --run-dir "$tmp/run-im" --export "$tmp/bundle-im")
grep -q '"method": "demonstration-assisted (imitation' "$tmp/bundle-im/manifest.json" || { echo "imitation bundle's manifest does not say how it was trained" >&2; exit 1; }
grep -q '"message_age"' "$tmp/bundle-im/manifest.json" || { echo "the aged smoke bundle's manifest has no message_age" >&2; exit 1; }
DGN_BUNDLE="$tmp/bundle-im" cargo test --locked --workspace --test bundle
"$swarmctl" eval --episodes 3 --agents 5 --policy "$tmp/bundle-im" --policy heuristic
echo "policy suite passed"
