#!/usr/bin/env bash
# Runs every test of the workspace: unit, integration (the spec vectors, the
# evaluator, the command line) and the benchmarks in test mode (each bench
# body once, so they cannot rot).
#
# Everything builds in the dev profile, which Cargo.toml optimises, so the
# heavy dependencies are compiled once.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --all-targets
