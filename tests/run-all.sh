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
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  -r sitl/tests/python/requirements.txt -r models/requirements.txt
export PLUMEPILOT_PYTHON="$PWD/$venv/bin/python"
cargo test --workspace --all-targets
