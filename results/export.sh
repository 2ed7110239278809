#!/usr/bin/env bash
# Copy a finished run into results/<algo>-<env>/ and evaluate it greedily on fresh episodes.
#   results/export.sh RUN_DIR EVAL_SEED [EPISODES]
# Writes: config.json progress.csv episodes.csv policy.npz (final) best_policy.npz curve.png
#         eval.json (policy.npz) eval_best.json (best_policy.npz): episode i is reset with EVAL_SEED + i.
set -euo pipefail
run=$1 seed=$2 episodes=${3:-100}
tinyrl=${TINYRL:-tinyrl}
algo=$(python3 -c "import json,sys; c=json.load(open(sys.argv[1])); print(c['run']['algo'] + '-' + c['run']['env'])" "$run/config.json")
out=$(dirname "$0")/$algo
mkdir -p "$out"
cp "$run"/{config.json,progress.csv,episodes.csv,policy.npz,best_policy.npz} "$out"/
"$tinyrl" plot "$run" --out "$out/curve.png" --title "$algo, seed $(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['run']['seed'])" "$run/config.json")"
"$tinyrl" eval "$out" --episodes "$episodes" --seed "$seed" --out "$out/eval.json"
"$tinyrl" eval "$out/best_policy.npz" --episodes "$episodes" --seed "$seed" --out "$out/eval_best.json"
