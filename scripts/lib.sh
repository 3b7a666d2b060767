# Helpers shared by scripts/test-all and the suites in scripts/ci.d. Sourced, not run.
#
#   swarmctl_env          cargo on PATH, SWARMCTL_CACHE set, SWARMCTL_TARGET = cargo's target dir
#   pip_install_pinned    installs a requirements file into a venv once per change of the file
#   swarmctl_venv NAME    the suite NAME's venv (sets VENV), installed or updated, under a lock
#   prepare_in_background what the suites will install (their venvs, chromium), started early
#   run_pytest LABEL ARGS runs pytest in $VENV; fails on failures and when nothing was collected
#   cargo_reusing LABEL   runs cargo ARGS...; after scripts/test-all's workspace build it fails
#                         if cargo compiled anything (every suite reuses that one build)
#   check_reused LABEL LOG [EXPECTED...]  the same check on the "Compiling" lines of a tool that
#                         runs cargo itself (maturin): none may be a crate the workspace built

swarmctl_env() {
  export SWARMCTL_CACHE="${SWARMCTL_CACHE:-$HOME/.cache/swarmctl}"
  mkdir -p "$SWARMCTL_CACHE"
  if ! command -v cargo >/dev/null 2>&1; then
    # shellcheck disable=SC1091
    [ -f "$HOME/.cargo/env" ] && . "$HOME/.cargo/env"
  fi
  # The same directory `cargo run` and `cargo test` use: ./target, or CARGO_TARGET_DIR when set
  # (.ci/run points it at the persistent cache).
  SWARMCTL_TARGET="$(cargo metadata --format-version 1 --no-deps --offline 2>/dev/null \
    | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])' 2>/dev/null \
    || echo "${CARGO_TARGET_DIR:-$PWD/target}")"
  export SWARMCTL_TARGET
}

# pip_install_pinned VENV REQUIREMENTS [PIP-ARGS...]: creates VENV if needed, installs
# REQUIREMENTS (with PIP-ARGS) when the file or the arguments changed since the last install
# (a stamp in the venv), with pip's normal output (what it downloads).
pip_install_pinned() {
  local venv="$1" req="$2"
  shift 2
  if [ ! -x "$venv/bin/python" ]; then
    echo "-- creating $venv"
    "${PYTHON:-python3}" -m venv "$venv"
  fi
  local stamp="$venv/.requirements.sha256" want
  want="$( { cat "$req"; echo "$*"; } | sha256sum | cut -d' ' -f1)"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "-- pip install ${*:+$* }-r $req (into $venv)"
    "$venv/bin/pip" install --disable-pip-version-check "$@" -r "$req"
    echo "$want" > "$stamp"
  else
    echo "-- $venv is up to date with $req"
  fi
}

# venv_spec NAME: the requirements file of suite NAME's venv and its extra pip arguments.
# The SITL suite's file lists its whole closure and installs with --no-deps: MAVProxy declares
# its map and GUI modules' dependencies (1 GB of OpenCV, VTK, matplotlib) that its console
# never imports (tests/python/sitl/requirements.txt).
venv_spec() {
  case "$1" in
    train) echo "training/requirements.txt" ;;
    sitl) echo "tests/python/sitl/requirements.txt --no-deps" ;;
    controller | figures | view | mavsdk) echo "tests/python/$1/requirements.txt" ;;
    *) echo "venv_spec: no venv named $1" >&2; return 1 ;;
  esac
}

# swarmctl_venv NAME: sets VENV to $SWARMCTL_CACHE/venv-NAME and installs or updates it
# (pip_install_pinned), holding a lock so that a background install (prepare_in_background)
# and the suite never install into the same venv at once: the suite waits for it, at most
# 30 min.
swarmctl_venv() {
  local spec
  spec="$(venv_spec "$1")" || return 1
  VENV="$SWARMCTL_CACHE/venv-$1"
  (
    flock -w 1800 9 || { echo "swarmctl_venv: $VENV.lock still held after 30 min" >&2; exit 1; }
    # shellcheck disable=SC2086
    pip_install_pinned "$VENV" $spec
  ) 9>"$VENV.lock"
}

# ensure_chromium: installs Debian's chromium with apt when it is missing (as root, or with
# passwordless sudo). The view suite's browser.
ensure_chromium() {
  command -v chromium >/dev/null 2>&1 && return 0
  echo "-- chromium is missing: apt-get install chromium (Debian's package)"
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo -n"
  (
    flock -w 1800 9 || { echo "ensure_chromium: lock still held after 30 min" >&2; exit 1; }
    command -v chromium >/dev/null 2>&1 && exit 0
    $sudo apt-get update -q && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium
  ) 9>"$SWARMCTL_CACHE/chromium.lock" || {
    echo "cannot install chromium (needs root or passwordless sudo, and apt's network): apt-get install chromium" >&2
    return 1
  }
}

# prepare_in_background VENV-NAME...: installs the named venvs, then chromium, one after the
# other in a background job while the caller goes on (scripts/test-all starts it before its
# cargo build: downloads and unpacking overlap the compile). Output goes to
# $SWARMCTL_CACHE/prepare.log; sets PREPARE_PID. A failure here is not fatal: each suite
# installs its own again, in the foreground, where the error shows.
prepare_in_background() {
  local log="$SWARMCTL_CACHE/prepare.log"
  (
    for name in "$@"; do
      swarmctl_venv "$name" || echo "-- (background) venv-$name failed; its suite will try again"
    done
    ensure_chromium || echo "-- (background) chromium failed; the view suite will try again"
  ) > "$log" 2>&1 < /dev/null &
  PREPARE_PID=$!
  echo "-- installing the suites' Python environments and chromium in the background (log: $log)"
}

# run_pytest LABEL PYTEST-ARGS...: runs `$VENV/bin/python -m pytest PYTEST-ARGS...`; fails
# when a test failed and when none was collected (pytest's exit 5: a suite that ran nothing
# has failed too).
run_pytest() {
  local label="$1" rc
  shift
  echo "-- pytest $*"
  set +e
  "$VENV/bin/python" -m pytest "$@"
  rc=$?
  set -e
  if [ "$rc" -eq 5 ]; then
    echo "$label: pytest collected no tests; that is a failure" >&2
    return 1
  elif [ "$rc" -ne 0 ]; then
    echo "$label suite failed (pytest exit $rc)" >&2
    return 1
  fi
  echo "$label suite passed"
}

# The package names cargo built in the workspace build, one per line (written by test-all).
built_list() { echo "$SWARMCTL_TARGET/.swarmctl-workspace-built"; }

# cargo_json_summary LABEL: reads cargo's JSON messages on stdin, prints "LABEL: N compiled, M
# reused" and the compiled units to stderr, and writes the compiled package names to fd 3.
cargo_json_summary() {
  python3 -c '
import json, sys
label = sys.argv[1]
compiled, fresh = [], 0
out = open(3, "w", closefd=False)
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") != "compiler-artifact":
        continue
    if m.get("fresh"):
        fresh += 1
    else:
        pkg = m["package_id"]
        # "registry+...#name@1.2.3", "path+file:///...#name@0.1.0" or "path+file:///.../name#0.1.0"
        tail = pkg.rsplit("#", 1)[-1]
        name = tail.split("@")[0] if "@" in tail else pkg.rsplit("#", 1)[0].rstrip("/").rsplit("/", 1)[-1]
        compiled.append("%s (%s)" % (name, m["target"]["name"]))
        print(name, file=out)
sys.stderr.write("%s: %d units compiled, %d reused\n" % (label, len(compiled), fresh))
for c in compiled:
    sys.stderr.write("  compiled %s\n" % c)
out.close()
' "$1"
}

# cargo_reusing LABEL CARGO-ARGS...: runs `cargo CARGO-ARGS... --message-format
# json-render-diagnostics`. With SWARMCTL_EXPECT_BUILT=1 (set by scripts/test-all once the
# workspace is built) it fails when cargo compiled any unit: the suites must reuse that build.
cargo_reusing() {
  local label="$1"
  shift
  local compiled
  compiled="$(mktemp)"
  set +e
  cargo "$@" --message-format json-render-diagnostics | cargo_json_summary "$label" 3>"$compiled"
  local rc="${PIPESTATUS[0]}"
  set -e
  if [ "$rc" -ne 0 ]; then
    rm -f "$compiled"
    echo "$label: cargo $* failed (exit $rc)" >&2
    return "$rc"
  fi
  if [ "${SWARMCTL_EXPECT_BUILT:-0}" = 1 ] && [ -s "$compiled" ]; then
    echo "$label: cargo $* compiled $(sort -u "$compiled" | tr '\n' ' ')after the workspace build;" \
      "it must reuse it (same profile, same unified features: build with --workspace, never -p)" >&2
    rm -f "$compiled"
    return 1
  fi
  rm -f "$compiled"
}

# check_reused LABEL LOG [EXPECTED...]: LOG holds cargo's human output ("Compiling NAME vX"),
# e.g. maturin's. Fails when a crate the workspace build compiled was compiled again, but for
# the EXPECTED ones (the crate being built itself, with other features).
check_reused() {
  local label="$1" log="$2" list
  shift 2
  local expected
  expected="$(printf '%s\n' "$@")"
  list="$(built_list)"
  local compiled again
  compiled="$(sed -n 's/^ *Compiling \([^ ]*\) .*/\1/p' "$log" | sort -u)"
  echo "$label: $(printf '%s' "$compiled" | grep -c . || true) crates compiled: $(echo $compiled)" >&2
  if [ "${SWARMCTL_EXPECT_BUILT:-0}" = 1 ] && [ -s "$list" ]; then
    again="$(comm -12 <(printf '%s\n' "$compiled" | sort -u) <(sort -u "$list") | grep -vxF -e "$expected" | grep . || true)"
    if [ -n "$again" ]; then
      echo "$label: compiled again what the workspace build already built: $(echo $again)" >&2
      return 1
    fi
  fi
}
