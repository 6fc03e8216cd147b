#!/usr/bin/env python3
"""Prints the reference-match table of docs/results/reference.md from the rows that
scripts/reference-match.sh wrote: one line per (implementation, label, data kind; collector v5's
`diverse` files are today's `navigate` data), its seeds' successes,
success % (mean and sample std over seeds), mean final distance and training steps/s.

usage: scripts/reference_table.py [DIR]   (default docs/results/reference)
"""
import glob, json, os, statistics, sys

root = sys.argv[1] if len(sys.argv) > 1 else "docs/results/reference"
groups = {}
for path in sorted(glob.glob(os.path.join(root, "*", "*__seed*.json"))):
    row = json.load(open(path))
    kind = row["dataset"].split("-")[0]
    if kind == "diverse" and "-c5" in row["dataset"]:
        kind = "navigate"  # collector v5's diverse data is v6's navigate data, array for array
    groups.setdefault((row["implementation"], row["label"], kind), []).append(row)

print("| implementation | config | data | successes per seed (of 50) | success % | final distance (m) | steps/s (1 core) |")
print("|---|---|---|---|---|---|---|")
for (impl, label, kind), rows in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][2], kv[0][0])):
    rows.sort(key=lambda r: r["seed"])
    rates = [100.0 * r["successes"] / r["episodes"] for r in rows]
    spread = f" ± {statistics.stdev(rates):.1f}" if len(rates) > 1 else ""
    seeds = ", ".join(f"{r['successes']} (s{r['seed']})" for r in rows)
    dist = statistics.mean(r["mean_final_distance"] for r in rows)
    sps = statistics.mean(r["steps_per_s"] for r in rows)
    print(f"| {impl} | `{label}` | {kind} | {seeds} | {statistics.mean(rates):.1f}{spread} | {dist:.1f} | {sps:.1f} |")
