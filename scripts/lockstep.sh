#!/usr/bin/env bash
# Issue 18's step-level check: one of OGBench's agents and waymark's agent of the same name from
# the same initial parameters on the same batches, update by update, on the reference-match data
# and budget (docs/results/reference.md, "Lockstep").
#   1. OGBench's agent is created (seed SEED), draws STEPS batches with its own sampler and trains on
#      them; waymark's loads the same initial parameters and trains on the same batches.
#   2. waymark's sampler draws STEPS batches; both learners train on those from the same start.
#   3. Each pair of runs is printed side by side, and the two samplers' goal statistics.
# usage: scripts/lockstep.sh OUT [AGENT] [STEPS] [SEED]
#   AGENT hiql (default), gcivl, gcbc, crl or qrl; about 10 minutes for HIQL at 2000 steps on one core.
# env: WAYMARK_BIN (default target/release/waymark), for collecting the dataset when not cached.
set -euo pipefail
cd "$(dirname "$0")/.."
out=$1 agent=${2:-hiql} steps=${3:-2000} seed=${4:-0}
preset=docs/results/presets/cpu-20k-300ep.toml
python=$(../shared/tools/ogbench-reference/setup.sh)
cargo build --release --quiet -p waymark-agents --example lockstep
lockstep=target/release/examples/lockstep
dataset=$("${WAYMARK_BIN:-target/release/waymark}" collect antmaze-medium-navigate-v0 --episodes 300 --steps 1000 --json \
  | "$python" -c 'import json, sys; print(json.load(sys.stdin)["path"])')
mkdir -p "$out/waymark-batches"
"$python" scripts/lockstep.py prepare --agent "$agent" --dataset "$dataset" --steps "$steps" --seed "$seed" --out "$out/ogbench-batches"
"$lockstep" update "$agent" "$preset" "$out/ogbench-batches/init.safetensors" "$out/ogbench-batches/batches.npz" "$out/ogbench-batches/waymark.jsonl"
"$lockstep" sample "$agent" "$preset" "$dataset" "$steps" "$seed" "$out/waymark-batches/sampled.npz"
"$python" scripts/lockstep.py prepare --agent "$agent" --dataset "$dataset" --steps "$steps" --seed "$seed" --out "$out/waymark-batches" \
  --batches "$out/waymark-batches/sampled.npz"
"$lockstep" update "$agent" "$preset" "$out/waymark-batches/init.safetensors" "$out/waymark-batches/batches.npz" "$out/waymark-batches/waymark.jsonl"
for d in ogbench-batches waymark-batches; do
  echo "## both learners on $d"
  "$python" scripts/lockstep.py compare "$out/$d" --agent "$agent"
done
echo "## the samplers"
"$python" scripts/lockstep.py stats "$out/ogbench-batches/batches.npz" "$out/waymark-batches/batches.npz"
