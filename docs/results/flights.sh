#!/usr/bin/env bash
# The flight benchmark of docs/results.md: 200 simulated surveys per row
# (seeds 1..200) against the PX4 mock on the virtual clock, the true source
# anywhere in the area, mean and filament plume, four planners.
# Writes docs/results/flights/PLUME--PLANNER.json. The paper's 20 moves
# (--no-stop) and the field belief of that table (field-plain.toml); the
# stop rule's benchmark is sure-table.sh.
set -euo pipefail
cd "$(dirname "$0")/../.."
seeds="${1:-1..200}"
cargo build --quiet
bin=target/debug/plumepilot
out=docs/results/flights
mkdir -p "$out"
planners=(
  "paper-infotaxis|--belief paper --no-stop"
  "field-infotaxis|--belief field --config docs/results/field-plain.toml --no-stop"
  "paper-fc-success|--belief paper --policy value-net --model models/fc-success.onnx --no-stop"
  "field-fc-field|--belief field --policy value-net --model models/fc-field.onnx --no-stop"
)
for plume in mean filament; do
  for p in "${planners[@]}"; do
    name="$plume--${p%%|*}"
    # shellcheck disable=SC2086
    $bin flights -q --seeds "$seeds" --autopilot px4 --plume "$plume" ${p#*|} --json "$out/$name.json"
  done
done
