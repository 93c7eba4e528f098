#!/usr/bin/env bash
# The fleet benchmark (docs/results.md, "Fleet"): `flights --drones N` for
# N = 1 to 4 under the default stop rule (sure at 0.95 on the location,
# held 2, at most 60 moves per drone), PX4 mock, mean and filament plumes,
# SEEDS seeds (default 1..200), and three drones through a mesh that drops
# 30% of the datagrams, and three drones with claims but no turn order or
# with start slots three cells apart.
# A fleet's belief keeps 2x2 sub-cell hypotheses
# (the fleet default); N = 1 is the single drone's default belief.
# Writes docs/results/fleet/N-PLUME[-VARIANT].json; fleet_table.py prints
# the table.
# Usage: bash docs/results/fleet.sh [SEEDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
seeds="${1:-1..200}"
bin="${PLUMEPILOT_BIN:-target/debug/plumepilot}"
[ -n "${PLUMEPILOT_BIN:-}" ] || cargo build --quiet
out=docs/results/fleet
mkdir -p "$out"
for plume in mean filament; do
  for n in 1 2 3 4; do
    $bin flights -q --seeds "$seeds" --plume "$plume" --drones "$n" --json "$out/$n-$plume.json" > /dev/null 2>&1
    echo "$n-$plume"
  done
done
$bin flights -q --seeds "$seeds" --plume mean --drones 3 --fleet-loss 0.3 --json "$out/3-mean-loss30.json" > /dev/null 2>&1
echo "3-mean-loss30"
# Claims only, no turn order: which coordination gives more per minute;
# and start slots three cells apart instead of one.
for plume in mean filament; do
  $bin flights -q --seeds "$seeds" --plume "$plume" --drones 3 --fleet-turn-wait-s 0 --json "$out/3-$plume-noturns.json" > /dev/null 2>&1
  echo "3-$plume-noturns"
  $bin flights -q --seeds "$seeds" --plume "$plume" --drones 3 --fleet-slot-spacing-cells 3 --json "$out/3-$plume-spacing3.json" > /dev/null 2>&1
  echo "3-$plume-spacing3"
done
python3 docs/results/fleet_table.py
