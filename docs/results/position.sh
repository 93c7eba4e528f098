#!/usr/bin/env bash
# The position belief's tables (docs/results.md, "Answers in metres"):
#   timing  200 filament flights, the cell default and the position belief
#           with plain Bayes, side by side (wall time of each)
#   table   the default in mean and filament flights, 200 seeds, at the
#           default budget (600 s, 150 moves) and twice it (1200 s, 240)
#   plain   the position belief with plain Bayes (temper 1.0), as table
#   depend  filament flights, 100 seeds, moves 60/120/240 (no time budget):
#           plain Bayes, temper 0.8 (the default), repeat correlation 0.05
#   eval    every eval world of the field table, EPISODES episodes
#   fleet   three drones, 100 seeds, mean and filament
# Writes docs/results/position/NAME.json.
# Usage: bash docs/results/position.sh [timing|table|plain|depend|eval|fleet|all] [EPISODES]
set -euo pipefail
cd "$(dirname "$0")/../.."
what="${1:-all}"
episodes="${2:-200}"
bin="${PLUMEPILOT_BIN:-target/debug/plumepilot}"   # a pinned copy while you edit
[ -n "${PLUMEPILOT_BIN:-}" ] || cargo build --quiet
out=docs/results/position
mkdir -p "$out"
fl() { # NAME ARGS...: one flights run
  local name=$1; shift
  $bin flights -q "$@" --json "$out/$name.json" > /dev/null
  echo "$name: $(python3 -c "import json,sys; d=json.load(open('$out/$name.json')); print('%.1f s' % d['wall_s'])")"
}
if [ "$what" = timing ] || [ "$what" = all ]; then
  fl timing-cell-default --seeds 1..200 --plume filament --config "$out/cell-default.toml"
  fl timing-position-plain --seeds 1..200 --plume filament --config "$out/plain.toml"
fi
if [ "$what" = table ] || [ "$what" = all ]; then
  for plume in mean filament; do
    fl "default-$plume" --seeds 1..200 --plume "$plume"
    fl "long-$plume" --seeds 1..200 --plume "$plume" --max-steps 240 --max-flight-s 1200
  done
fi
if [ "$what" = plain ] || [ "$what" = all ]; then
  for plume in mean filament; do
    fl "plain-default-$plume" --seeds 1..200 --plume "$plume" --config "$out/plain.toml"
    fl "plain-long-$plume" --seeds 1..200 --plume "$plume" --max-steps 240 --max-flight-s 1200 --config "$out/plain.toml"
  done
fi
if [ "$what" = depend ] || [ "$what" = all ]; then
  for steps in 60 120 240; do
    fl "depend-plain-$steps" --seeds 1..100 --plume filament --max-steps "$steps" --max-flight-s 0 --config "$out/plain.toml"
    fl "depend-temper-0.8-$steps" --seeds 1..100 --plume filament --max-steps "$steps" --max-flight-s 0 --config "$out/temper-0.8.toml"
    fl "depend-repeat-0.05-$steps" --seeds 1..100 --plume filament --max-steps "$steps" --max-flight-s 0 --config "$out/repeat-0.05.toml"
  done
fi
if [ "$what" = eval ] || [ "$what" = all ]; then
  # shellcheck source=docs/results/worlds.sh
  source docs/results/worlds.sh
  for row in "${rows[@]}"; do
    # shellcheck disable=SC2086
    $bin eval -q --stop --belief field --episodes "$episodes" --seed 1 ${row#*|} --json "$out/eval-${row%%|*}.json" > /dev/null
    echo "eval-${row%%|*}"
  done
fi
if [ "$what" = fleet ] || [ "$what" = all ]; then
  for plume in mean filament; do
    fl "fleet3-$plume" --seeds 1..100 --plume "$plume" --drones 3
  done
fi
