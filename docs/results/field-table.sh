#!/usr/bin/env bash
# The field table of docs/results.md: every world row with every planner
# column, 5,000 episodes a cell, seed 1 (the same episodes in every cell).
# Writes docs/results/field/ROW--COLUMN.json; field_table.py prints the
# markdown. Usage: bash docs/results/field-table.sh [EPISODES [COLUMN]]
# The field columns use the field belief of that table (field-plain.toml:
# Poisson laws, plain Bayes), not today's calibrated default; the
# "sure answers" table (sure-table.sh) has both. The fc-field column runs
# the net on the belief it is retargeted to, today's default (the table's
# column was measured at commit f92b184, with the net on the plain belief).
set -euo pipefail
cd "$(dirname "$0")/../.."
episodes="${1:-5000}"
bin=target/debug/plumepilot
cargo build --quiet
out=docs/results/field
mkdir -p "$out"
# shellcheck source=docs/results/worlds.sh
source docs/results/worlds.sh
columns=(
  "paper-infotaxis|--belief paper"
  "field-infotaxis|--belief field --config docs/results/field-plain.toml"
  "field-source-infotaxis|--belief field --config docs/results/field-plain.toml --objective source"
  "paper-fc-success|--belief paper --policy value-net --model models/fc-success.onnx"
  "field-subcell3-infotaxis|--belief field --config docs/results/field-subcell3.toml"
  "field-fc-field|--belief field --policy value-net --model models/fc-field.onnx"
)
only="${2:-}"   # a column name: run only that column
for row in "${rows[@]}"; do
  for col in "${columns[@]}"; do
    [ -n "$only" ] && [ "${col%%|*}" != "$only" ] && continue
    name="${row%%|*}--${col%%|*}"
    # shellcheck disable=SC2086
    $bin eval -q --episodes "$episodes" --seed 1 ${row#*|} ${col#*|} --json "$out/$name.json" > /dev/null
    echo "$name"
  done
done
