#!/usr/bin/env bash
# Trains and evaluates the shipped value nets from scratch (paper setting).
# Each training run is resumable: run this again after an interruption and it
# continues from the last checkpoint (saved every two minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PLUMEPILOT_PYTHON:-target/pyenv/bin/python}
cargo build
./target/debug/plumepilot kernel --out target/kernel
cd models
# FC: 3 x 32 ReLU, remaining-steps input, one thread per run: 4,000 iterations,
# then 3,000 more at a lower learning rate (the shipped fc.onnx).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/fc-plain --resume \
  --entropy-input false --threads 1 --eval-every 200
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/fc-plain --resume \
  --iterations 7000 --lr 1e-4 --lr-final 1e-5 --export ../target/train/fc-plain/model.onnx
# CNN: 4 conv layers of 16 filters (3x3, ReLU, 2/2 average pooling), linear output
# (the shipped cnn.onnx stopped at iteration 1,324 of this schedule).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/cnn16 --resume \
  --arch cnn --width 16 --iterations 2000 --grad-steps 4 --episodes-per-iteration 10 --memory 4000 \
  --eps-decay-iterations 300 --eval-every 200 --eval-episodes 1000 --threads 1 \
  --export ../target/train/cnn16/model.onnx
cd ..
for name in fc cnn; do
  run=$([ "$name" = fc ] && echo fc-plain || echo cnn16)
  ./target/debug/plumepilot eval --policy value-net --model "target/train/$run/model.onnx" \
    --episodes 5000 --seed 1 --json "docs/results/value-net-$name.json"
done
