#!/usr/bin/env bash
# The recordings in the real rerun viewer: writes one recording of each kind with BINARY (an
# oracle rollout, a dataset's inspection, a short training run and its evaluation), opens each
# in the viewer of the pinned version (rerun-sdk in python/requirements-test.txt) on a virtual X
# display (Xvfb, Vulkan on Mesa's lavapipe: scripts/setup-system.sh), screenshots the window
# and checks that it shows what the layout puts first: the maze with the episodes' paths, the
# dataset's coverage, the training curves. SHOTS keeps the screenshots (default: a temporary
# directory, removed).
# usage: viewer-test.sh BINARY [SHOTS]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
binary="$(realpath "${1:?usage: viewer-test.sh BINARY [SHOTS]}")"
venv="$("$root/scripts/setup-python.sh")"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
shots="${2:-$work/shots}"
mkdir -p "$shots"
export WAYMARK_DATA="$work/data"
start=$(date +%s)

"$binary" rollout antmaze-medium-v0 --episodes 3 --record "$work/rollout.rrd" >/dev/null
dataset="$("$binary" collect antmaze-medium-navigate-v0 --episodes 20 --steps 500 --json | "$venv/bin/python" -c 'import json, sys; print(json.load(sys.stdin)["path"])')"
"$binary" dataset inspect "$dataset" --record "$work/dataset.rrd" >/dev/null
"$binary" train gcbc --env pointmaze-medium-navigate-v0 --preset smoke --out "$work/run" >/dev/null
cp "$work/run/train.rrd" "$work/train.rrd"
"$binary" eval "$work/run" --episodes 4 --record "$work/eval.rrd" >/dev/null
echo "viewer-test: wrote 4 recordings in $(( $(date +%s) - start )) s" >&2

# The window is drawn at twice its size (2800 x 1720 pixels); the screen is taller than twice
# that so the pointer, at the screen's centre, is below the window and hovers over nothing.
# The 0.36.3 viewer panics on its way out after saving the screenshot under Xvfb ("Failed to
# take store hub from the Viewer"), so the exit status says nothing: the saved file does.
# `--persist-state false` keeps the viewer's state out of ~/.local/share/rerun (a restored
# window size also adds an error toast over the first frames).
for kind in rollout eval dataset train; do
    RERUN_ANALYTICS=0 timeout 300 xvfb-run -a -s "-screen 0 3000x3600x24" \
        "$venv/bin/rerun" "$work/$kind.rrd" --persist-state false --renderer vulkan --window-size 1400x860 --screenshot-to "$shots/$kind.png" \
        >"$work/$kind.log" 2>&1 || true
    if ! grep -q "Screenshot saved" "$work/$kind.log" || [ ! -s "$shots/$kind.png" ]; then
        cat "$work/$kind.log" >&2
        echo "viewer-test: the viewer saved no screenshot of $kind.rrd" >&2
        exit 1
    fi
done
"$venv/bin/python" "$root/scripts/viewer_check.py" "$shots"
echo "viewer-test: 4 screenshots checked in $(( $(date +%s) - start )) s" >&2
