#!/usr/bin/env bash
# Update speed of one agent, OGBench's code against waymark's, side by side: each trains for 3000
# updates of the reference-match budget (batch 256, 256x256 networks, the cpu-20k-300ep data) on
# its own core at the same time, with nothing else running; steps/s are measured between updates
# 1000 and 3000, after OGBench's JIT compilation and waymark's warm-up.
# usage: scripts/reference-speed.sh AGENT   (hiql | gcbc | gcivl | gciql | crl | qrl)
set -euo pipefail
cd "$(dirname "$0")/.."
agent=$1
tools=../shared/tools/ogbench-reference
python=$("$tools/setup.sh")
waymark=${WAYMARK_BIN:-target/release/waymark}
dataset=$("$waymark" collect antmaze-medium-navigate-v0 --episodes 300 --steps 1000 --json \
  | "$python" -c 'import json, sys; print(json.load(sys.stdin)["path"])')
work=$(mktemp -d)
sed 's/^train_steps = .*/train_steps = 3000/; s/^name = .*/name = "speed-3k"/' docs/results/presets/cpu-20k-300ep.toml > "$work/speed.toml"
taskset -c 0 "$python" "$tools/reference.py" train --agent "$agent" --dataset "$dataset" --steps 3000 --batch 256 \
  --hidden 256,256 --out "$work/ogbench" > "$work/ogbench.log" 2>&1 &
RAYON_NUM_THREADS=1 taskset -c 1 "$waymark" train "$agent" --env antmaze-medium-navigate-v0 --dataset "$dataset" \
  --preset "$work/speed.toml" --out "$work/waymark" --json > "$work/waymark.json" 2> "$work/waymark.log" &
wait
"$python" - "$work" "$agent" <<'PY'
import json, sys
work, agent = sys.argv[1:]
log = {r["step"]: r["time"] for r in json.load(open(f"{work}/ogbench/train_log.json"))["log"]}
ogbench = 2000 / (log[3000] - log[1000])
rows = [json.loads(l) for l in open(f"{work}/waymark/metrics.jsonl")]
rates = [r["metrics"]["steps_per_second"] for r in rows if r.get("split") == "train" and r["step"] in (2000, 3000)]
waymark = len(rates) / sum(1 / r for r in rates)  # each row's rate covers its 1000 steps
cpu = open("/proc/cpuinfo").read().split("model name")[1].split("\n")[0].strip(": \t")
print(json.dumps({"agent": agent, "ogbench_steps_per_s": round(ogbench, 1), "waymark_steps_per_s": round(waymark, 1),
                  "ratio_waymark_over_ogbench": round(waymark / ogbench, 2), "cpu": cpu, "threads": 1}))
PY
rm -rf "$work"
