#!/usr/bin/env bash
# Issue 18: an agent of OGBench's own code or of waymark's on the same data, budget and task, one
# row of docs/results/reference.md. Both train for 20k updates at batch 256 with 256x256 networks
# on the cpu-20k-300ep preset's dataset (antmaze-medium-navigate, 300 x 1000 episodes, collected by
# waymark into its cache) and evaluate on antmaze-medium's D4RL task for 50 episodes at
# temperature 0: OGBench's agent (../shared/reference/ogbench-impls, run by
# ../shared/tools/ogbench-reference/reference.py) in OGBench's env, waymark's in its own (the ant
# is the same bit for bit). Writes OUT/IMPL/LABEL__seedS.json: successes, mean final distance,
# steps/s, the commands and the commit.
#
# usage: scripts/reference-match.sh IMPL AGENT SEED [LABEL] [-- extra train args]
#   IMPL:  ogbench | waymark
#   AGENT: ogbench: hiql | gcbc | gcivl | gciql | crl | qrl (their defaults are the antmaze-navigate settings)
#          waymark: any `waymark agents` name
#   LABEL: the row's name (default AGENT); extra args go to the trainer, e.g. for waymark
#          `-- --set low_temperature=1`, for OGBench `-- --set low_alpha=1.0`.
# env: DATA (default antmaze-medium-navigate-v0: the dataset's id; antmaze-medium-diverse-v0 for
#      D4RL-style data), OUT (default docs/results/reference), RUNS (default runs/reference),
#      WAYMARK_BIN and, for a
#      binary copied away from its checkout, WAYMARK_COMMIT (the commit it was built from).
# Threads: run it under `taskset -c N` to pin both trainers to one core.
set -euo pipefail
cd "$(dirname "$0")/.."
impl=$1 agent=$2 seed=$3 label=${4:-$2}
shift $(( $# < 4 ? $# : 4 )); [ "${1:-}" = "--" ] && shift
out=${OUT:-docs/results/reference}/$impl
run=${RUNS:-runs/reference}/$impl/${label}__seed${seed}
waymark=${WAYMARK_BIN:-target/release/waymark}
preset=docs/results/presets/cpu-20k-300ep.toml
tools=../shared/tools/ogbench-reference
python=$("$tools/setup.sh")
data=${DATA:-antmaze-medium-navigate-v0}
dataset=$("$waymark" collect "$data" --episodes 300 --steps 1000 --json \
  | "$python" -c 'import json, sys; print(json.load(sys.stdin)["path"])')
commit=${WAYMARK_COMMIT:-$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- agents baselines src datasets envs || echo -dirty)}
mkdir -p "$run" "$out"
case $impl in
  ogbench)
    train=("$python" "$tools/reference.py" train --agent "$agent" --dataset "$dataset" --steps 20000 \
      --batch 256 --hidden 256,256 --seed "$seed" --out "$run" "$@")
    eval=("$python" "$tools/reference.py" eval --run "$run" --maze medium --task d4rl --episodes 50)
    [ -f "$run/agent.pkl" ] || "${train[@]}" > "$run/train.log" 2>&1
    "${eval[@]}" > "$run/eval.log" 2>&1
    ;;
  waymark)
    train=("$waymark" train "$agent" --env "$data" --dataset "$dataset" --preset "$preset" \
      --seed "$seed" --out "$run" --json "$@")
    eval=("$waymark" eval "$run" --json)
    "${train[@]}" > "$run/train.json" 2> "$run/train.log"
    "${eval[@]}" > "$run/eval-report.json" 2> "$run/eval.log"
    ;;
  *) echo "IMPL must be ogbench or waymark, not $impl" >&2; exit 2 ;;
esac
"$python" - "$impl" "$run" "$out/${label}__seed${seed}.json" "$label" "$agent" "$seed" "$dataset" "$commit" "${train[*]}" "${eval[*]}" <<'PY'
import json, os, sys
impl, run, dest, label, agent, seed, dataset, commit, train_cmd, eval_cmd = sys.argv[1:]
if impl == "ogbench":
    s = json.load(open(os.path.join(run, "train_log.json")))["summary"]
    e = json.load(open(os.path.join(run, "eval_medium_d4rl_agent.pkl.json")))
    steps, seconds, sps = s["steps"], s["train_seconds"], s["steps_per_s"]
else:
    t = json.load(open(os.path.join(run, "train.json")))
    e = json.load(open(os.path.join(run, "eval-report.json")))
    steps, seconds, sps = t["steps"], t["total_seconds"], t["steps"] / t["total_seconds"]
result = {"implementation": impl, "label": label, "agent": agent, "seed": int(seed), "steps": steps,
          "successes": e["successes"], "episodes": e["episodes"], "mean_final_distance": e["mean_final_distance"],
          "train_seconds": seconds, "steps_per_s": sps, "dataset": os.path.basename(dataset),
          "commit": commit, "cpu": open("/proc/cpuinfo").read().split("model name")[1].split("\n")[0].strip(": \t"),
          "train": train_cmd, "eval": eval_cmd}
tmp = dest + ".tmp"
json.dump(result, open(tmp, "w"), indent=1); os.replace(tmp, dest)
print(json.dumps(result))
PY
