#!/usr/bin/env bash
# Side-by-side training-step speed: waymark (learn/benches/learning_speed.rs) against PyTorch
# (benches/torch_step.py), on CPU in f32, the same value and policy MLPs and the same step
# (forward, MSE, backward, Adam, loss read back). Runs ROUNDS interleaved rounds (waymark, then
# torch), prints each round, the median over rounds and the ratio waymark/torch per model, and
# says whether the bars hold: value ratio <= 2.0, policy ratio <= 1.5. Writes it all as JSON
# to $OUT. Always exits 0 when both benches ran; read the "holds" fields for the verdict.
#
# Environment:
#   THREADS=2            threads for both (also sets RAYON_/OMP_/MKL_NUM_THREADS)
#   ROUNDS=3             interleaved rounds
#   OUT=target/bench-vs-torch.json   (relative to the repository root)
#   WAYMARK_TORCH_VENV=$HOME/.cache/waymark/torch-venv
#                        virtualenv for torch; created once with `pip install torch numpy`
#                        from PyPI (the default Linux wheel pulls ~5 GB of CUDA wheels; only
#                        the CPU is used)
#   WAYMARK_BENCH_CMD    replaces the waymark command, for testing this script without a
#                        build: split on spaces, run with `--json --threads N --warmup 10
#                        --steps 50` appended, and must print a JSON line with value_ms and
#                        policy_ms (the last stdout line starting with `{` is taken), e.g.
#                        WAYMARK_BENCH_CMD='printf %s\n {"framework":"waymark","value_ms":9,"policy_ms":2}'
#                        When set, the `cargo bench --no-run` build is skipped.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
THREADS=${THREADS:-2}
ROUNDS=${ROUNDS:-3}
OUT=${OUT:-target/bench-vs-torch.json}
venv=${WAYMARK_TORCH_VENV:-$HOME/.cache/waymark/torch-venv}
py="$venv/bin/python"
export RAYON_NUM_THREADS=$THREADS OMP_NUM_THREADS=$THREADS MKL_NUM_THREADS=$THREADS
bench_args=(--json --threads "$THREADS" --warmup 10 --steps 50)

if ! { [ -x "$py" ] && "$py" -c 'import torch, numpy' 2>/dev/null; }; then
  echo "bench-vs-torch: installing torch and numpy into $venv (about 5 GB, once)" >&2
  python3 -m venv "$venv"
  "$py" -m pip install --quiet torch numpy
fi

if [ -n "${WAYMARK_BENCH_CMD:-}" ]; then
  read -r -a rust_cmd <<<"$WAYMARK_BENCH_CMD"
else
  rust_cmd=(cargo bench -p waymark-learn --bench learning_speed --)
  echo "bench-vs-torch: building the waymark bench" >&2
  cargo bench -p waymark-learn --bench learning_speed --no-run
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
last_json() { grep '^{' | tail -n 1 || true; }

for round in $(seq 1 "$ROUNDS"); do
  echo "bench-vs-torch: round $round/$ROUNDS: waymark" >&2
  line=$("${rust_cmd[@]}" "${bench_args[@]}" | last_json) \
    || { echo "bench-vs-torch: the waymark bench failed: ${rust_cmd[*]} ${bench_args[*]}" >&2; exit 1; }
  [ -n "$line" ] || { echo "bench-vs-torch: the waymark bench printed no JSON line" >&2; exit 1; }
  echo "$line" >>"$tmp/waymark.jsonl"
  echo "bench-vs-torch: round $round/$ROUNDS: torch" >&2
  line=$("$py" benches/torch_step.py --threads "$THREADS" --warmup 10 --steps 50 | last_json) \
    || { echo "bench-vs-torch: benches/torch_step.py failed" >&2; exit 1; }
  [ -n "$line" ] || { echo "bench-vs-torch: benches/torch_step.py printed no JSON line" >&2; exit 1; }
  echo "$line" >>"$tmp/torch.jsonl"
done

mkdir -p "$(dirname "$OUT")"
"$py" - "$tmp/waymark.jsonl" "$tmp/torch.jsonl" "$OUT" "$THREADS" <<'PY'
import json, os, platform, statistics, sys

waymark_file, torch_file, out_path, threads = sys.argv[1:]
read = lambda f: [json.loads(line) for line in open(f) if line.strip()]
waymark, torch = read(waymark_file), read(torch_file)
bars = {"value": 2.0, "policy": 1.5}

def median(runs, key):
    vals = [r[key] for r in runs if r.get(key) is not None]
    return statistics.median(vals) if vals else None

def cpu_model():
    try:
        return next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        return platform.machine()

fmt = lambda v: "-" if v is None else f"{v:.2f}"
cpu = cpu_model()
print(f"bench-vs-torch: {len(waymark)} rounds, {threads} threads, torch {torch[0].get('version')}"
      f", {cpu}, {os.cpu_count()} cpus")
print(f"{'':8}{'value waymark':>14}{'value torch':>13}{'policy waymark':>16}{'policy torch':>14}   (ms/step)")
for i, (w, t) in enumerate(zip(waymark, torch), 1):
    print(f"{'round ' + str(i):8}{fmt(w.get('value_ms')):>14}{fmt(t.get('value_ms')):>13}"
          f"{fmt(w.get('policy_ms')):>16}{fmt(t.get('policy_ms')):>14}")

summary, all_hold = {}, True
for model, bar in bars.items():
    w, t = median(waymark, f"{model}_ms"), median(torch, f"{model}_ms")
    ratio = w / t if w is not None and t else None
    holds = ratio is not None and ratio <= bar
    all_hold &= holds
    summary[model] = {"waymark_ms": w, "torch_ms": t, "ratio": ratio, "bar": bar, "holds": holds}
s = summary
print(f"{'median':8}{fmt(s['value']['waymark_ms']):>14}{fmt(s['value']['torch_ms']):>13}"
      f"{fmt(s['policy']['waymark_ms']):>16}{fmt(s['policy']['torch_ms']):>14}")
for model, r in summary.items():
    verdict = "holds" if r["holds"] else "FAILS" if r["ratio"] is not None else "FAILS (not measured)"
    print(f"{model} ratio waymark/torch {fmt(r['ratio'])} (bar <= {r['bar']}): {verdict}")
print("bars: all hold" if all_hold else "bars: NOT all hold")

with open(out_path, "w") as f:
    json.dump({"threads": int(threads), "rounds": len(waymark), "cpu": cpu, "cpu_count": os.cpu_count(),
               "waymark": waymark, "torch": torch, "summary": summary, "all_hold": all_hold},
              f, indent=2)
    f.write("\n")
print(f"wrote {out_path}")
PY
