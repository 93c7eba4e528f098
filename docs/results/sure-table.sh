#!/usr/bin/env bash
# The "sure answers" table of docs/results.md: every world of the field
# table (eval, EPISODES episodes a cell, seed 1) and the mean and filament
# plumes (flights, seeds 1..200, PX4 mock), each planner under the stop rule
# (sure at 0.95 on the location, held 2 updates, budget 60 steps).
# Writes docs/results/sure/ROW--PLANNER.json; sure_table.py prints the
# markdown. Usage: bash docs/results/sure-table.sh [EPISODES [SEEDS [PLANNER]]]
set -euo pipefail
cd "$(dirname "$0")/../.."
episodes="${1:-2000}"
seeds="${2:-1..200}"
only="${3:-}"   # a planner name: run only that planner
bin=target/debug/plumepilot
cargo build --quiet
out=docs/results/sure
mkdir -p "$out"
# shellcheck source=docs/results/worlds.sh
source docs/results/worlds.sh
planners=(
  "field-default|--belief field"
  "field-plain|--belief field --config docs/results/field-plain.toml"
  "paper-infotaxis|--belief paper"
  "field-fc-field|--belief field --policy value-net --model models/fc-field.onnx"
)
for p in "${planners[@]}"; do
  [ -n "$only" ] && [ "${p%%|*}" != "$only" ] && continue
  for row in "${rows[@]}"; do
    name="${row%%|*}--${p%%|*}"
    # shellcheck disable=SC2086
    $bin eval -q --stop --episodes "$episodes" --seed 1 ${row#*|} ${p#*|} --json "$out/$name.json" > /dev/null
    echo "$name"
  done
  for plume in mean filament; do
    name="flights-$plume--${p%%|*}"
    # shellcheck disable=SC2086
    $bin flights -q --seeds "$seeds" --autopilot px4 --plume "$plume" ${p#*|} --json "$out/$name.json" > /dev/null
    echo "$name"
  done
done
