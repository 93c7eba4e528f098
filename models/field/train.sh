#!/usr/bin/env bash
# Trains models/fc-field.onnx, the field belief's value net (models/README.md):
# 1. the trainer's kernel of the field belief with the atmosphere known
#    (models/field/one-atmosphere.toml: cell-averaged laws over 5 x 5 source
#    positions and the 0.5 m hover error, the 1e-3 floor);
# 2. model-based value iteration with a terminal success cost of 30 nats,
#    continued from fc-success.onnx's weights (same architecture and input);
# 3. `eval --samples` with the cell belief (every atmosphere, one hypothesis
#    a cell, models/field/cell.toml), for its signature and check walks, and
#    `plumetrain retarget` to that belief.
# Resumable like models/reproduce.sh. About 15 min on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
py=${PLUMEPILOT_PYTHON:-$PWD/target/pyenv/bin/python}
cargo build
./target/debug/plumepilot kernel --belief field --config models/field/one-atmosphere.toml --out target/fieldnet/kernel1
./target/debug/plumepilot eval -q --belief field --config models/field/cell.toml --episodes 10 --samples target/field-belief > /dev/null
cd models
"$py" -m plumetrain train --kernel ../target/fieldnet/kernel1 --run ../target/train/fc-field1 --resume \
  --entropy-input false --threads 2 --iterations 1500 --lr 1e-4 --lr-final 1e-5 --memory 40000 \
  --eps-start 0.05 --eps-decay-iterations 500 --eval-every 250 --eval-episodes 1000 --terminal-success 30 \
  --init-from fc-success.onnx --no-progress --export ../target/train/fc-field1/model.onnx
"$py" -m plumetrain retarget ../target/train/fc-field1/model.onnx --samples ../target/field-belief --out fc-field.onnx
