#!/usr/bin/env bash
# The stop-rule value net (models/README.md, "The stop-rule net"):
# infotaxis's surveys under the default stop rule and position belief in
# four eval worlds, then fits to their cost to go of the shipped summary net
# (models/stop-summary.onnx is this script's it0-summary.onnx) and of the
# fully convolutional net (the tests' tests/data/nets/stop-fcn-e0.onnx).
# About 7 min of episodes and 3 min of fitting on 2 cores.
#
# Usage: bash models/stopnet.sh [OUT_DIR]   (default target/stopnet; a path
# relative to the repository, as the net's metadata records it)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/stopnet}"
bin="${PLUMEPILOT_BIN:-target/debug/plumepilot}"
py="${PLUMEPILOT_PYTHON:-target/pyenv/bin/python}"
[ -x "$bin" ] || cargo build --bin plumepilot
mkdir -p "$out"
py="$(cd "$(dirname "$py")" && pwd)/$(basename "$py")"
cs="--world-source continuous --world-position-sd-m 0.5"
ev() { $bin eval -q --stop --belief field --threads 2 "$@"; }
ev --episodes 300 --seed 1001 $cs --samples "$out/it0/cs" > "$out/it0-cs.txt"
ev --episodes 100 --seed 2001 $cs --world-V 3 --samples "$out/it0/v15" > "$out/it0-v15.txt"
ev --episodes 100 --seed 3001 $cs --world-zero-p 0.3 --samples "$out/it0/zero03" > "$out/it0-zero03.txt"
ev --episodes 100 --seed 4001 $cs --world-V 1 --samples "$out/it0/v05" > "$out/it0-v05.txt"
dirs=("../$out/it0/cs" "../$out/it0/v15" "../$out/it0/zero03" "../$out/it0/v05")
(cd models && "$py" -m plumetrain stopnet "${dirs[@]}" --arch summary --out "../$out/it0-summary.onnx" \
    --epochs 20 --lr 3e-3 --threads 2)
(cd models && "$py" -m plumetrain stopnet "${dirs[@]}" --arch fcn --out "../$out/it0-fcn.onnx" \
    --epochs 10 --threads 2)
