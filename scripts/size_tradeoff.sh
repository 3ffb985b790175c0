#!/usr/bin/env bash
# Accuracy side of the network-size trade-off (docs/model.md "Sizes"): trains each size with
# the shipped recipe (config/train_default.yaml) cut to the same short schedule, so every run
# is fully annealed on the same budget, then exports it and scores it on the validation sets
# that `rumpl train` writes into OUT/history.json. Speed: bench/lifter_speed.py.
#
#   bash scripts/size_tradeoff.sh [STEPS] [OUT]        # defaults: 1500 runs/sizes
#
# About 15-20 minutes per size on 2 CPU cores (one trains, one generates batches).
set -euo pipefail
STEPS=${1:-1500}
OUT=${2:-runs/sizes}
PY=${PY:-.venv/bin/python}
mkdir -p "$OUT"
declare -A SIZES=(
  [small]="{dim: 64, heads: 4, vft_depth: 1, pft_depth: 2, mlp_ratio: 2.0}"
  [default]="{dim: 128, heads: 4, vft_depth: 1, pft_depth: 3, mlp_ratio: 2.0}"
  [d128_v2_p4]="{dim: 128, heads: 4, vft_depth: 2, pft_depth: 4, mlp_ratio: 2.0}"
)
for name in small default d128_v2_p4; do
  cfg="$OUT/$name.yaml"
  sed -e "s/^model: .*/model: ${SIZES[$name]}/" -e "s/^steps: .*/steps: $STEPS/" \
      -e "s/^eval_every: .*/eval_every: 500/" config/train_default.yaml > "$cfg"
  "$PY" -m rumpl_ros.cli.main train --config "$cfg" --out "$OUT/$name" --no-resume
  "$PY" -m rumpl_ros.cli.main export "$OUT/$name/last.pt" -o "$OUT/$name/model.ts"
done
