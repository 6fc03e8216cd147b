#!/usr/bin/env python3
"""Successes and mean final distance to the goal at every evaluated budget of each training run
of a bench out dir, read from the runs' own files: the `eval` rows of `metrics.jsonl` (the
preset's `eval_at`, on the training env), and `eval.json`, `eval@ENV.json` and
`eval@ENV.stepN.json` (the final evaluation and the EVAL@TRAIN envs' curve points). The bench
tables give the distances' means over seeds; this gives each run's, at every budget, which is
where docs/results/qphil.md takes its per-seed distances from.

usage: scripts/run_distances.py BENCH_OUT_DIR   (the dir holding runs/)
"""
import glob, json, os, re, sys

root = sys.argv[1]
for run in sorted(glob.glob(os.path.join(root, "runs", "*"))):
    points = {}  # env -> {budget: (successes, episodes, distance)}
    metrics = os.path.join(run, "metrics.jsonl")
    for line in open(metrics) if os.path.exists(metrics) else []:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a torn last line of a run killed while writing it
        if row.get("split") == "eval":
            m = row["metrics"]
            points.setdefault("training env", {})[row["step"]] = (round(m["success_rate"] * m["episodes"]), int(m["episodes"]), m["mean_final_distance"])
    for path in glob.glob(os.path.join(run, "eval*.json")):
        name = re.fullmatch(r"eval(?:@([^.]+))?(?:\.step(\d+))?\.json", os.path.basename(path))
        if not name:
            continue  # quick looks (`eval --episodes`, `.seedS`, `.tT`) are not the bench's
        e = json.load(open(path))
        budget = int(name.group(2)) if name.group(2) else "final"
        points.setdefault(name.group(1) or "training env", {})[budget] = (e["successes"], e["episodes"], e["mean_final_distance"])
    print(os.path.basename(run))
    for env, by_budget in points.items():
        order = sorted(by_budget, key=lambda b: (b == "final", 0 if b == "final" else b))
        text = " / ".join(f"{b}: {by_budget[b][0]} of {by_budget[b][1]} ({by_budget[b][2]:.1f} m)" for b in order)
        print(f"  {env}: {text}")
