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
#   flights21, flights41  the mock's mean and filament plumes on 21 x 21
#            and 41 x 41 cells of 10 m (docs/results/large/grid-21.toml,
#            grid-41.toml), seeds 1..SEEDS41
#   depth2   the net one and two moves ahead (--depth 2: about 20 times
#            a depth-1 decision's cost), both on cells throughout, in
#            continuous-sd05, EPISODES2 episodes, written to OUT/depth2/
# Writes docs/results/stopnet/NAME.json (OUT=DIR elsewhere). WHO=net (or
# infotaxis) runs one planner's rows only (after a retrained net:
# infotaxis's rows do not change). COARSE_PLAN=F passes `--coarse-plan F`
# to every run (2: plan on the whole belief throughout, the rows of
# docs/results/stopnet/whole/). THREADS=K runs every row on K worker
# threads (default 2).
# Usage: bash docs/results/stopnet.sh [eval|flights|grid21|flights21|flights41|depth2|all] [EPISODES] [SEEDS] [EPISODES21] [SEEDS41] [EPISODES2]
set -euo pipefail
cd "$(dirname "$0")/../.."
what="${1:-all}"
episodes="${2:-100}"
seeds="${3:-50}"
episodes21="${4:-20}"
seeds41="${5:-30}"
episodes2="${6:-50}"
bin="${PLUMEPILOT_BIN:-target/debug/plumepilot}"   # a pinned copy while you edit
[ -n "${PLUMEPILOT_BIN:-}" ] || cargo build --quiet
out="${OUT:-docs/results/stopnet}"
net=(--policy value-net --model models/stop-summary.onnx)
plan=()
[ -z "${COARSE_PLAN:-}" ] || plan=(--coarse-plan "$COARSE_PLAN")
plan+=(--threads "${THREADS:-2}")
mkdir -p "$out"
cs="--world-source continuous --world-position-sd-m 0.5"
who="${WHO:-both}"
mine() { [ "$who" = both ] || [ "$who" = "$1" ]; }
ev() { # NAME ARGS...: one eval run under the stop rule
  local name=$1; shift
  mine "${name##*-}" || return 0
  # shellcheck disable=SC2086
  $bin eval -q --stop --belief field --seed 1 "${plan[@]}" "$@" --json "$out/$name.json" > /dev/null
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
fl() { # PREFIX SEEDS ARGS...: mean and filament flights, both planners
  local prefix=$1 n=$2; shift 2
  for plume in mean filament; do
    if mine infotaxis; then
      $bin flights -q --seeds "1..$n" --plume "$plume" "${plan[@]}" "$@" --json "$out/$prefix-$plume-infotaxis.json" > /dev/null
      echo "$prefix-$plume-infotaxis"
    fi
    if mine net; then
      $bin flights -q --seeds "1..$n" --plume "$plume" "${plan[@]}" "$@" "${net[@]}" --json "$out/$prefix-$plume-net.json" > /dev/null
      echo "$prefix-$plume-net"
    fi
  done
}
if [ "$what" = flights ] || [ "$what" = all ]; then
  fl flights "$seeds"
fi
if [ "$what" = grid21 ] || [ "$what" = all ]; then
  # shellcheck disable=SC2086
  ev grid21-infotaxis --episodes "$episodes21" --grid-size 21 $cs
  # shellcheck disable=SC2086
  ev grid21-net --episodes "$episodes21" --grid-size 21 $cs "${net[@]}"
fi
for n in 21 41; do
  if [ "$what" = "flights$n" ] || [ "$what" = all ]; then
    fl "grid$n" "$seeds41" --config "docs/results/large/grid-$n.toml"
  fi
done
if [ "$what" = depth2 ] || [ "$what" = all ]; then
  # Both depths on cells throughout (--coarse-plan 0): two moves ahead on
  # the whole belief costs about a second a decision.
  mkdir -p "$out/depth2"
  for d in 1 2; do
    # shellcheck disable=SC2086
    $bin eval -q --stop --belief field --seed 1 --threads "${THREADS:-2}" --coarse-plan 0 --episodes "$episodes2" $cs \
      "${net[@]}" --depth "$d" --json "$out/depth2/eval-continuous-sd05-net-depth$d-cells.json" > /dev/null
    echo "depth2/eval-continuous-sd05-net-depth$d-cells"
  done
fi
