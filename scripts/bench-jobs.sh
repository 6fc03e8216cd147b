#!/usr/bin/env bash
# Does `waymark bench --jobs N` pay? Update steps/s of each agent at a preset's network and batch
# sizes (agents/benches/agent_speed.rs, synthetic AntMaze batches): on 2 threads alone, on
# 1 thread alone, and on 1 thread while a second copy runs on the other core. Run it on an idle
# 2-core machine; writes target/bench-jobs/*.txt and prints the throughput ratio
# (2 x one-beside-another) / (2 threads).
#   scripts/bench-jobs.sh [PRESET] [AGENTS]     STEPS=50 by default
set -euo pipefail
cd "$(dirname "$0")/.."
preset=${1:-docs/results/presets/cpu-50k.toml}
agents=${2:-gcbc,hgcbc,gcivl,hiql-norep,hiql}
steps=${STEPS:-50}
bin=$(cargo bench -q -p waymark-agents --bench agent_speed --no-run --message-format=json \
    | python3 -c 'import json,sys; print([m["executable"] for m in map(json.loads, sys.stdin) if m.get("executable")][-1])')
out=target/bench-jobs
mkdir -p "$out"
run() { "$bin" --presets "$PWD/$preset" --agents "$agents" --steps "$steps" --threads "$1"; }
run 2 > "$out/two-threads.txt"
run 1 > "$out/one-thread.txt"
run 1 > "$out/beside-a.txt" & run 1 > "$out/beside-b.txt"; wait
python3 - "$out" <<'PY'
import sys
out = sys.argv[1]
def rates(name):
    rows = [l.split() for l in open(f"{out}/{name}.txt").read().splitlines()[1:] if l.strip()]
    return {r[0]: float(r[3]) for r in rows}
two, one, a, b = (rates(n) for n in ["two-threads", "one-thread", "beside-a", "beside-b"])
print(f"{'agent':<11} {'2 threads':>10} {'1 thread':>9} {'1 beside 1':>11} {'jobs 2 / 1 job':>15}")
for agent in two:
    beside = (a[agent] + b[agent]) / 2
    print(f"{agent:<11} {two[agent]:>10.0f} {one[agent]:>9.0f} {beside:>11.0f} {2 * beside / two[agent]:>15.2}")
PY
