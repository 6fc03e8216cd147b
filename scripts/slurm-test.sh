#!/usr/bin/env bash
# The cluster path against a real Slurm (issue 25): installs Debian's slurm-wlm and munge when
# missing, starts munged, slurmctld and slurmd on this host (a one-node cluster whose state,
# logs and munge socket live in a temporary directory), runs `waymark bench prepare` on a tiny
# matrix (smoke-sized preset, 2 agents x 1 env x 2 seeds), submits its job array with
# `sbatch --wait`, merges the cells, and checks that the table equals one process's bench of the
# same matrix. The daemons are stopped on every exit path.
#
# Usage: scripts/slurm-test.sh WAYMARK_BINARY   (make test passes target/debug/waymark)
set -euo pipefail
waymark=$(realpath "${1:?usage: scripts/slurm-test.sh WAYMARK_BINARY}")

missing=()
command -v slurmctld >/dev/null 2>&1 || missing+=(slurm-wlm)
command -v munged >/dev/null 2>&1 || missing+=(munge)
if [ ${#missing[@]} -gt 0 ]; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    echo "installing ${missing[*]} (Debian packages) for the Slurm test" >&2
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

work=$(mktemp -d /tmp/waymark-slurm.XXXXXX)
pids=()
stop() {
    # Daemons first (slurmd, slurmctld, munged), then their files.
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
    done
    rm -rf "$work"
}
trap stop EXIT

# munge: its own socket and files, run as root (--force), with the package's key.
/usr/sbin/munged --force --socket="$work/munge.sock" --pid-file="$work/munged.pid" \
    --log-file="$work/munged.log" --seed-file="$work/munged.seed" --key-file=/etc/munge/munge.key
pids+=("$(cat "$work/munged.pid")")

# The controller and the node at 127.0.0.1: no name lookup of this host is needed.
host=$(hostname -s)
export SLURM_CONF="$work/slurm.conf"
mkdir -p "$work/state" "$work/spool"
cat > "$SLURM_CONF" <<EOF
ClusterName=waymark-test
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge.sock
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
$(slurmd -C | head -n 1) NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do [ -s "$work/slurmd.pid" ] && [ -s "$work/slurmctld.pid" ] && break; sleep 0.1; done
pids=("$(cat "$work/slurmd.pid")" "$(cat "$work/slurmctld.pid")" "${pids[@]}")
for _ in $(seq 150); do sinfo -h -o %T 2>/dev/null | grep -qx idle && break; sleep 0.2; done
sinfo -h -o %T | grep -qx idle || { echo "slurm-test: the node never became idle" >&2; cat "$work/slurmctld.log" "$work/slurmd.log" >&2; exit 1; }

export WAYMARK_DATA="$work/data"
cat > "$work/tiny.toml" <<'EOF'
name = "tiny"
description = "the Slurm test's budget"
train_steps = 200
batch_size = 64
log_every = 50
validate_every = 100
checkpoint_every = 100
eval_episodes = 4
actor_hidden = [32, 32]
value_hidden = [32, 32]

[dataset]
episodes = 6
steps = 200
EOF
cd "$work"
matrix=(--agents gcbc,gcivl --envs pointmaze-medium-navigate-v0 --seeds 0..2 --preset tiny.toml)
"$waymark" bench prepare "${matrix[@]}" --out cluster --cpus-per-task 1
sbatch --wait cluster/bench.sbatch
[ "$(ls cluster/cells | wc -l)" -eq 4 ] || { echo "slurm-test: expected 4 cells" >&2; cat cluster/logs/* >&2; exit 1; }
"$waymark" bench merge cluster >/dev/null
"$waymark" bench "${matrix[@]}" --out local >/dev/null 2>&1
# The tables, without the fields that name where and when a cell ran.
python3 - <<'EOF'
import json, sys
def entries(d):
    t = json.load(open(f"{d}/table.json"))
    return [{k: e[k] for k in ("env", "agent", "n", "mean", "std", "ci95", "per_seed")} for e in t["entries"]]
cluster, local = entries("cluster"), entries("local")
if cluster != local:
    sys.exit(f"slurm-test: the job array's table differs from one process's:\n{cluster}\n{local}")
print(f"slurm-test: the job array's table equals one process's ({len(cluster)} entries, 4 cells)")
EOF
