#!/usr/bin/env bash
# The flight benchmark of docs/results.md: 200 simulated surveys per row
# (seeds 1..200) against the PX4 mock on the virtual clock, the true source
# anywhere in the area, mean and filament plume, four planners.
# Writes docs/results/flights/PLUME--PLANNER.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
seeds="${1:-1..200}"
cargo build --quiet
bin=target/debug/plumepilot
out=docs/results/flights
mkdir -p "$out"
planners=(
  "paper-infotaxis|--belief paper"
  "field-infotaxis|--belief field"
  "paper-fc-success|--belief paper --policy value-net --model models/fc-success.onnx"
  "field-fc-field|--belief field --policy value-net --model models/fc-field.onnx"
)
for plume in mean filament; do
  for p in "${planners[@]}"; do
    name="$plume--${p%%|*}"
    # shellcheck disable=SC2086
    $bin flights -q --seeds "$seeds" --autopilot px4 --plume "$plume" ${p#*|} --json "$out/$name.json"
  done
done
