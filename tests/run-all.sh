#!/usr/bin/env bash
# Runs every test of the workspace: unit, integration (the spec vectors, the
# evaluator, the command line, the simulated world, the pymavlink client) and
# the benchmarks in test mode (each bench body once, so they cannot rot).
#
# Python packages the tests need (pymavlink for the ground-station tests,
# PyTorch and onnxruntime for the trainer's tests) are installed, pinned, in
# target/pyenv.
# Everything builds in the dev profile, which Cargo.toml optimises, so the
# heavy dependencies are compiled once.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/pyenv
if [ ! -x "$venv/bin/python" ]; then
  mkdir -p target
  python3 -m venv "$venv"
fi
# The trainer's wheels are about 3 GB: a download that arrives corrupted
# (pip then refuses it by its hash) is fetched again, uncached, twice at most.
pip_install() {
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$@" \
    -r sitl/tests/python/requirements.txt -r models/requirements.txt
}
pip_install || { echo "pip install failed: retrying without the cache" >&2; pip_install --no-cache-dir; } \
  || { echo "pip install failed again: one last try" >&2; pip_install --no-cache-dir; }
export PLUMEPILOT_PYTHON="$PWD/$venv/bin/python"
# cargo-deb, pinned, for the package test (tests/package.rs).
deb_version=3.8.0
if ! target/tools/bin/cargo-deb --version 2>/dev/null | grep -q "$deb_version"; then
  cargo install cargo-deb --version "$deb_version" --locked --no-default-features --root target/tools --quiet
fi
# A real-SITL (or mavlink-router) test that cannot run here skips itself
# and leaves a marker with the reason; its own message is captured with
# its output, so the skips are listed at the end, on screen.
skips=target/real-sitl-skips
rm -rf "$skips"
status=0
# Every test binary runs, so that one failure does not hide the rest.
cargo test --workspace --all-targets --no-fail-fast || status=$?
n=0
if [ -d "$skips" ]; then
  for f in "$skips"/*; do
    [ -e "$f" ] || continue
    echo "real-SITL test $(basename "$f") SKIPPED: $(cat "$f")"
    n=$((n + 1))
  done
fi
if [ "$n" -eq 0 ]; then
  echo "real-SITL and router tests: none skipped"
else
  echo "real-SITL and router tests: $n skipped (they need ../shared/sitl, ../shared/mavlink-router and network namespaces; docs/testing.md)"
fi
exit "$status"
