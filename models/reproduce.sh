#!/usr/bin/env bash
# Trains and evaluates the shipped value nets from scratch (paper setting).
# Each training run is resumable: run this again after an interruption and it
# continues from the last checkpoint (saved every two minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PLUMEPILOT_PYTHON:-$PWD/target/pyenv/bin/python}
cargo build
./target/debug/plumepilot kernel --out target/kernel
cd models
# FC: 3 x 32 ReLU, remaining-steps input, one thread per run: 4,000 iterations,
# then 3,000 more at a lower learning rate (the shipped fc.onnx).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/fc-plain --resume \
  --entropy-input false --threads 1 --eval-every 200
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/fc-plain --resume \
  --iterations 7000 --lr 1e-4 --lr-final 1e-5 --export ../target/train/fc-plain/model.onnx
# FC with a terminal success cost (beyond the paper): first from random weights with
# the horizon's value at 10 nats * (1 - P(success)), a larger replay memory and a
# slower exploration decay. The shipped run began with --iterations 7500 and was
# shortened to this 5,000-iteration schedule at iteration 91, on two threads from
# iteration 1,238 (train_log.jsonl and the model's metadata log every command).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/fc-success10 --resume \
  --entropy-input false --threads 2 --iterations 5000 --lr 3e-4 --lr-final 2e-5 --memory 40000 \
  --eps-decay-iterations 1000 --eval-every 500 --terminal-success 10 \
  --export ../target/train/fc-success10/model.onnx
# ... then 2,500 iterations more from its weights with a cost of 30 nats (the shipped
# fc-success.onnx; its logged --init-from names the 10-nat net, then shipped under that name).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/fc-success --resume \
  --entropy-input false --threads 1 --iterations 2500 --lr 1e-4 --lr-final 1e-5 --memory 40000 \
  --eps-start 0.05 --eps-decay-iterations 1000 --eval-every 250 --terminal-success 30 \
  --init-from ../target/train/fc-success10/model.onnx --export ../target/train/fc-success/model.onnx
# CNN: 4 conv layers of 16 filters (3x3, ReLU, 2/2 average pooling), linear output
# (the shipped cnn.onnx stopped at iteration 1,324 of this schedule).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/cnn16 --resume \
  --arch cnn --width 16 --iterations 2000 --grad-steps 4 --episodes-per-iteration 10 --memory 4000 \
  --eps-decay-iterations 300 --eval-every 200 --eval-episodes 1000 --threads 1 \
  --export ../target/train/cnn16/model.onnx
# ... and continued with a terminal success cost of 10 nats (the shipped cnn-success.onnx;
# its logged --init-from names models/cnn.onnx, the same net).
"$py" -m plumetrain train --kernel ../target/kernel --run ../target/train/cnn-success --resume \
  --arch cnn --width 16 --iterations 1500 --grad-steps 4 --episodes-per-iteration 10 --memory 4000 \
  --eps-start 0.05 --eps-decay-iterations 300 --eval-every 250 --eval-episodes 1000 --threads 1 \
  --lr 1e-4 --lr-final 1e-5 --terminal-success 10 --init-from ../target/train/cnn16/model.onnx \
  --export ../target/train/cnn-success/model.onnx
cd ..
for name in fc fc-success cnn cnn-success; do
  case $name in fc) run=fc-plain ;; cnn) run=cnn16 ;; *) run=$name ;; esac
  ./target/debug/plumepilot eval --policy value-net --model "target/train/$run/model.onnx" \
    --episodes 5000 --seed 1 --json "docs/results/value-net-$name.json"
done
