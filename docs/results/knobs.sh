#!/usr/bin/env bash
# The calibration knobs of the field belief measured against each other
# (docs/results.md, "Sure answers"): flights under the default stop rule
# (sure at 0.95 on the location, held 2, budget 60 moves), PX4 mock, mean
# and filament plume, SEEDS seeds (default 1..200; the sub-cell rows of the
# table used 1..100). Writes docs/results/knobs/NAME-PLUME.json.
# Usage: bash docs/results/knobs.sh [SEEDS [NAME]]
set -euo pipefail
cd "$(dirname "$0")/../.."
seeds="${1:-1..200}"
only="${2:-}"
bin=target/debug/plumepilot
cargo build --quiet
out=docs/results/knobs
mkdir -p "$out"
# Every knob written out (sub-cell hypotheses K, dispersion, temper, and
# any extra lines): the rows do not move when the default does.
knobs=(
  "plain|1|0.0|1.0|"
  "temper-0.7|1|0.0|0.7|"
  "temper-0.5|1|0.0|0.5|"
  "temper-0.3|1|0.0|0.3|"
  "dispersion-0.5|1|0.5|1.0|"
  "dispersion-1.5|1|1.5|1.0|"
  "meander-20|1|0.0|1.0|meander_deg = [-20.0, 0.0, 20.0]\nmeander_stay = 0.5"
  "subcell-2|2|0.0|1.0|"
  "subcell-2-temper-0.7|2|0.0|0.7|"
  "subcell-3|3|0.0|1.0|"
  "subcell-3-temper-0.7|3|0.0|0.7|"
  "dispersion-0.5-temper-0.8|1|0.5|0.8|"
)
for k in "${knobs[@]}"; do
  name="${k%%|*}"
  [ -n "$only" ] && [ "$name" != "$only" ] && continue
  IFS="|" read -r _ subs d t extra <<< "$k"
  cfg="$out/$name.toml"
  printf "[belief]\nsource_hypotheses = $subs\ndispersion = $d\ntemper = $t\n$extra\n" > "$cfg"
  for plume in mean filament; do
    $bin flights -q --seeds "$seeds" --plume "$plume" --config "$cfg" --json "$out/$name-$plume.json" > /dev/null
    echo "$name-$plume"
  done
done
