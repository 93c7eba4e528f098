#!/usr/bin/env bash
# The stop-rule net against infotaxis (docs/results.md, "The stop-rule
# value net"), the same belief (the default position belief), stop rule and
# seeds for both:
#   eval     eval worlds: continuous-sd05 (a training world, other seeds)
#            and the held-out V2 (V = 4) and wind15 (15-degree wind offset),
#            EPISODES episodes, seed 1
#   flights  the mock's mean and filament plumes, seeds 1..SEEDS
#   grid21   continuous-sd05 on a 21 x 21 grid (the net trained on 11 x 11),
#            EPISODES21 episodes
# Writes docs/results/stopnet/NAME.json. WHO=net (or infotaxis) runs one
# planner's rows only (after a retrained net: infotaxis's rows do not change).
# Usage: bash docs/results/stopnet.sh [eval|flights|grid21|all] [EPISODES] [SEEDS] [EPISODES21]
set -euo pipefail
cd "$(dirname "$0")/../.."
what="${1:-all}"
episodes="${2:-100}"
seeds="${3:-50}"
episodes21="${4:-20}"
bin="${PLUMEPILOT_BIN:-target/debug/plumepilot}"   # a pinned copy while you edit
[ -n "${PLUMEPILOT_BIN:-}" ] || cargo build --quiet
out=docs/results/stopnet
net=(--policy value-net --model models/stop-summary.onnx)
mkdir -p "$out"
cs="--world-source continuous --world-position-sd-m 0.5"
who="${WHO:-both}"
mine() { [ "$who" = both ] || [ "$who" = "$1" ]; }
ev() { # NAME ARGS...: one eval run under the stop rule
  local name=$1; shift
  mine "${name##*-}" || return 0
  # shellcheck disable=SC2086
  $bin eval -q --stop --belief field --threads 2 --seed 1 "$@" --json "$out/$name.json" > /dev/null
  echo "$name"
}
if [ "$what" = eval ] || [ "$what" = all ]; then
  for row in "continuous-sd05|" "continuous-sd05-V2|--world-V 4" "continuous-sd05-wind15|--world-wind-offset-deg 15"; do
    name=${row%%|*}
    # shellcheck disable=SC2086
    ev "eval-$name-infotaxis" --episodes "$episodes" $cs ${row#*|}
    # shellcheck disable=SC2086
    ev "eval-$name-net" --episodes "$episodes" $cs ${row#*|} "${net[@]}"
  done
fi
if [ "$what" = flights ] || [ "$what" = all ]; then
  for plume in mean filament; do
    if mine infotaxis; then
      $bin flights -q --seeds "1..$seeds" --plume "$plume" --json "$out/flights-$plume-infotaxis.json" > /dev/null
      echo "flights-$plume-infotaxis"
    fi
    if mine net; then
      $bin flights -q --seeds "1..$seeds" --plume "$plume" "${net[@]}" --json "$out/flights-$plume-net.json" > /dev/null
      echo "flights-$plume-net"
    fi
  done
fi
if [ "$what" = grid21 ] || [ "$what" = all ]; then
  # shellcheck disable=SC2086
  ev grid21-infotaxis --episodes "$episodes21" --grid-size 21 $cs
  # shellcheck disable=SC2086
  ev grid21-net --episodes "$episodes21" --grid-size 21 $cs "${net[@]}"
fi
