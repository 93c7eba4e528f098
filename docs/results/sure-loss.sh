#!/usr/bin/env bash
# Where the sure answers are lost (docs/results.md, "Sure answers"): the
# default field belief and stop rule with a longer budget, a lower
# confidence, and on the source instead of the location; PX4 mock flights,
# seeds 1..200. Writes docs/results/sure-loss/NAME-PLUME.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=target/debug/plumepilot
cargo build --quiet
out=docs/results/sure-loss
mkdir -p "$out"
runs=(
  "budget-120|--max-steps 120"
  "budget-240|--max-steps 240"
  "confidence-0.9|--confidence 0.9"
  "hold-4|--hold-steps 4"
  "on-source|--stop-on source"
)
for r in "${runs[@]}"; do
  for plume in mean filament; do
    # shellcheck disable=SC2086
    $bin flights -q --seeds 1..200 --plume "$plume" ${r#*|} --json "$out/${r%%|*}-$plume.json" > /dev/null
    echo "${r%%|*}-$plume"
  done
done
