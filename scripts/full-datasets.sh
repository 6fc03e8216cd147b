#!/usr/bin/env bash
# Collects the eight full-size play/diverse datasets (D4RL size: 1000 x 1000 steps + 100
# validation episodes, noise 0.2, seed 0; one goal per episode, collector v6) into the cache, or
# reuses them, and prints the table of docs/results/datasets.md: collection time, file size,
# validate, coverage, goals per episode and how well relabelled goals fit the expert's heading.
# Needs `make demo` (or `cargo build --release`) first; about 30 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
B=${WAYMARK_BIN:-./target/release/waymark}
echo "| dataset | collect s (2 threads) | steps/s | train file MB | validate | cells visited | min / max visits per cell | goals per episode | pairs at their goal | off > 45° | off > 90° |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for maze in medium large ultra extreme; do
    for kind in play diverse; do
        report=$($B collect "antmaze-$maze-$kind-v0" --json)
        file=$(python3 -c 'import json,sys; print(json.load(sys.stdin)["path"])' <<<"$report")
        timing=$(python3 -c '
import json, sys
d = json.load(sys.stdin)
print("reused | -" if d["reused"] else "%.0f | %.0f" % (d["seconds"], d["steps_per_second"]))' <<<"$report")
        size=$(python3 -c 'import os,sys; print("%.0f" % (os.path.getsize(sys.argv[1]) / 1e6))' "$file")
        checks=$($B dataset validate "$file" --json | python3 -c '
import json, sys
d = json.load(sys.stdin)
print("%d/%d" % (sum(c["passed"] for c in d["checks"]), len(d["checks"])))')
        coverage=$($B dataset inspect "$file" --json | python3 -c '
import json, sys
d = json.load(sys.stdin); c = d["coverage"]; r = d["relabel"]
v = [x for row in c["visits"] for x in row if x > 0]
print("%d/%d | %d / %d | %.1f | %.1f%% | %.1f%% | %.1f%%" % (c["visited_cells"], c["free_cells"], min(v), max(v),
      d["goals_per_trajectory"], 100 * r["reached"], 100 * r["off_45"], 100 * r["off_90"]))')
        echo "| antmaze-$maze $kind | $timing | $size | $checks | $coverage |"
    done
done
