#!/bin/bash
# End-to-end test of the Slurm launchers (deploy/slurm/) on a one-node cluster on localhost:
#
#   1. installs Debian's slurm-wlm, munge (and jq) when missing (apt-get; needs root),
#   2. builds run_bev, merge_bev and make_dataset (release) unless BEVRT_BIN is given,
#   3. makes a 40-frame set with make_dataset and runs it once locally (the reference),
#   4. writes a munge key, slurm.conf and spool folders into a temporary folder and starts
#      munged, slurmctld and slurmd there (own socket, free ports: nothing system-wide),
#   5. submits the 4-shard array and the merge job (deploy/slurm/submit.sh),
#   6. kills one shard mid-run (scontrol requeuehold: the task's processes are killed, it goes
#      back to pending, held), checks it left completed frames and no summary, releases it:
#      Slurm re-runs it and run_bev.sbatch's --resume keeps those frames,
#   7. waits for the merge, then checks: every PNG of the local run is in exactly one shard
#      and equal byte for byte, no shard has a PNG the local run lacks, merged metrics.json
#      equals the local one byte for byte and the mIoU values are equal, the killed shard's
#      summary counts the kept frames as resumed,
#   8. stops the daemons it started (by their pids) and removes the folder.
#
# Exit 0 only when every check holds. Environment:
#   BEVRT_BIN           folder with prebuilt run_bev / merge_bev / make_dataset (skips cargo)
#   BEVRT_SLURM_DIR     work folder (default: a new mktemp folder), removed unless KEEP=1
#   BEVRT_SLURM_FRAMES  frames of the set [40];  BEVRT_SLURM_SHARDS  N [4]
#   BEVRT_SLURM_KILL    which shard is killed mid-run [1]
#   KEEP=1              keep the work folder (logs, outputs) for inspection
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
frames=${BEVRT_SLURM_FRAMES:-40}
shards=${BEVRT_SLURM_SHARDS:-4}
victim=${BEVRT_SLURM_KILL:-1}
t0=$SECONDS

log() { echo "[test_slurm $((SECONDS - t0))s] $*" >&2; }
fail() {
    echo "test_slurm: FAIL: $*" >&2
    exit 1
}

# --- 1. packages -------------------------------------------------------------------------
need=()
for c in slurmctld:slurmctld slurmd:slurmd sbatch:slurm-client munged:munge jq:jq; do
    command -v "${c%%:*}" >/dev/null 2>&1 || need+=("${c##*:}")
done
if ((${#need[@]})); then
    # slurm-wlm pulls in slurmctld, slurmd and the client commands.
    pkgs=(slurm-wlm munge jq)
    log "installing ${pkgs[*]} (missing: ${need[*]})"
    sudo=()
    [[ $(id -u) == 0 ]] || sudo=(sudo)
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq "${pkgs[@]}" >/dev/null
fi
for c in slurmctld slurmd sbatch squeue scontrol scancel sinfo munged jq; do
    command -v "$c" >/dev/null 2>&1 || fail "$c not found after installing"
done

# --- 2. binaries ----------------------------------------------------------------------------
if [[ -n "${BEVRT_BIN:-}" ]]; then
    bin=$(realpath "$BEVRT_BIN")
else
    log "cargo build --release (run_bev, merge_bev, make_dataset)"
    (cd "$root" && cargo build --release -q --example run_bev --example merge_bev --example make_dataset)
    bin=$root/target/release/examples
fi
for b in run_bev merge_bev make_dataset; do
    [[ -x "$bin/$b" ]] || fail "$bin/$b missing"
done

# --- work folder and cleanup ------------------------------------------------------------------
work=${BEVRT_SLURM_DIR:-$(mktemp -d /tmp/bevrt-slurm.XXXXXX)}
mkdir -p "$work"
work=$(realpath "$work")
pids=()
jobs_submitted=()
cleanup() {
    local rc=$?
    set +e
    if ((${#jobs_submitted[@]})) && [[ -n "${SLURM_CONF:-}" ]]; then
        scancel "${jobs_submitted[@]}" 2>/dev/null
        # Let slurmd end the cancelled steps before it is stopped itself.
        for _ in $(seq 100); do
            [[ -z "$(squeue -h -o %i 2>/dev/null)" ]] && break
            sleep 0.2
        done
    fi
    # Our daemons only, by the pids we started, newest first (slurmd before slurmctld before munged).
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        kill "${pids[i]}" 2>/dev/null
    done
    for p in "${pids[@]}"; do
        for _ in $(seq 50); do
            kill -0 "$p" 2>/dev/null || break
            sleep 0.1
        done
        kill -9 "$p" 2>/dev/null
    done
    # slurmstepd detaches from slurmd; one left behind (a step killed with its daemon) is
    # found by this cluster's SLURM_CONF in its environment and ended by its pid.
    if [[ -n "${SLURM_CONF:-}" ]]; then
        for p in $(pgrep -x slurmstepd); do
            # (the step may end between pgrep and the read: the redirect's error is dropped too)
            if { tr '\0' '\n' <"/proc/$p/environ"; } 2>/dev/null | grep -qx "SLURM_CONF=$SLURM_CONF"; then
                pkill -9 -P "$p" 2>/dev/null
                kill -9 "$p" 2>/dev/null
            fi
        done
    fi
    if ((rc != 0)); then
        for f in "$work"/slurm/*.log "$work"/out/logs/*.log; do
            [[ -f "$f" ]] && { echo "--- $f (last lines)" >&2; tail -n 15 "$f" >&2; }
        done
    fi
    if [[ "${KEEP:-0}" == 1 || $rc != 0 ]]; then
        echo "test_slurm: work folder kept: $work" >&2
    else
        rm -rf "$work"
    fi
    if ((rc == 0)); then echo "test_slurm: PASS ($((SECONDS - t0)) s)"; fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# --- 3. the set and the local reference run ----------------------------------------------
log "make_dataset: $frames frames"
"$bin/make_dataset" --out "$work/data" --frames "$frames" --seed 1919 --split 0,0,1 --force >/dev/null
set_dir=$work/data/test
log "local reference run"
"$bin/run_bev" --input "$set_dir" --out "$work/local" -q >"$work/local.txt" 2>"$work/local.err" ||
    fail "local run_bev failed: $(cat "$work/local.txt" "$work/local.err")"
log "$(cat "$work/local.txt")"

# --- 4. munge and a one-node Slurm cluster --------------------------------------------------
free_port() {
    local p=$1
    while (: </dev/tcp/127.0.0.1/"$p") 2>/dev/null; do p=$((p + 1)); done
    echo "$p"
}
ctld_port=$(free_port $((16817 + RANDOM % 2000)))
slurmd_port=$(free_port $((ctld_port + 1)))
host=$(hostname -s)
mkdir -p "$work/munge" "$work/slurm/state" "$work/slurm/spool"
# 711: clients (sbatch, slurmd) must reach the socket inside.
chmod 711 "$work/munge"
dd if=/dev/urandom of="$work/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$work/munge/munge.key"
sock=$work/munge/munge.socket
# --force: the folder is ours but under /tmp, whose permissions munged otherwise refuses.
munged --foreground --force --key-file="$work/munge/munge.key" --socket="$sock" \
    --pid-file="$work/munge/munged.pid" --log-file="$work/munge/munged.log" \
    --seed-file="$work/munge/munged.seed" >"$work/munge/munged.out" 2>&1 &
pids+=($!)

export SLURM_CONF=$work/slurm/slurm.conf
cat >"$SLURM_CONF" <<EOF
# One-node test cluster of scripts/test_slurm.sh (root in a container: no cgroups, no accounting).
ClusterName=bevrt-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$sock
StateSaveLocation=$work/slurm/state
SlurmdSpoolDir=$work/slurm/spool/%n
SlurmctldPidFile=$work/slurm/slurmctld.pid
SlurmdPidFile=$work/slurm/slurmd.pid
SlurmctldLogFile=$work/slurm/slurmctld.log
SlurmdLogFile=$work/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SchedulerType=sched/builtin
# Schedule every few seconds, not every minute: the released shard and the merge start promptly.
SchedulerParameters=sched_interval=2
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
JobRequeue=1
KillWait=5
MinJobAge=3600
NodeName=bevnode NodeHostname=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=bevnode Default=YES MaxTime=INFINITE State=UP
EOF
for _ in $(seq 50); do
    [[ -S "$sock" ]] && break
    sleep 0.1
done
[[ -S "$sock" ]] || fail "munged did not start ($work/munge/munged.log)"
log "starting slurmctld (port $ctld_port) and slurmd (port $slurmd_port)"
slurmctld -D -i -f "$SLURM_CONF" >"$work/slurm/slurmctld.out" 2>&1 &
pids+=($!)
sleep 1
slurmd -D -f "$SLURM_CONF" -N bevnode >"$work/slurm/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 120); do
    state=$(sinfo -h -n bevnode -o %T 2>/dev/null || true)
    [[ "$state" == idle* ]] && break
    sleep 0.5
done
[[ "$state" == idle* ]] || fail "node bevnode not idle (sinfo: \`$state\`)"
log "cluster up: bevnode $state"

# --- 5. submit the array and the merge job ------------------------------------------------
out=$work/out
read -r array merge < <(cd "$work" && BEVRT_BIN="$bin" "$root/deploy/slurm/submit.sh" "$set_dir" "$out" "$shards")
[[ -n "$array" && -n "$merge" ]] || fail "submit.sh printed no job ids"
jobs_submitted=("$array" "$merge")
log "submitted array $array (0-$((shards - 1))) and merge $merge (afterok:$array)"

task_state() { squeue -h -j "${array}_$1" -o %T 2>/dev/null | head -n 1; }
records() { find "$out/$1/frames" -name '*.json' 2>/dev/null | wc -l; }

# --- 6. kill one shard mid-run, then let Slurm re-run it (--resume) -------------------------
deadline=$((SECONDS + 900))
while :; do
    ((SECONDS < deadline)) || fail "shard $victim never ran two frames"
    if [[ -f "$out/$victim/summary.json" ]]; then
        fail "shard $victim finished before it could be killed (raise BEVRT_SLURM_FRAMES)"
    fi
    [[ "$(task_state "$victim")" == RUNNING ]] && (($(records "$victim") >= 2)) && break
    sleep 0.2
done
log "shard $victim running with $(records "$victim") frames complete: scontrol requeuehold"
scontrol requeuehold "${array}_$victim"
for _ in $(seq 300); do
    st=$(task_state "$victim")
    reason=$(squeue -h -j "${array}_$victim" -o %r 2>/dev/null | head -n 1)
    [[ "$st" == PENDING ]] && break
    sleep 0.2
done
[[ "$st" == PENDING ]] || fail "shard $victim not pending after requeuehold (state $st)"
# Its processes are gone once Slurm reports it requeued; give the kill a moment to land.
sleep 1
if pgrep -f -- "--shard $victim/$shards " >/dev/null; then
    fail "shard $victim's run_bev still running after requeuehold"
fi
kept=$(records "$victim")
[[ ! -f "$out/$victim/summary.json" ]] || fail "shard $victim wrote its summary: it was not killed mid-run"
((kept >= 2)) || fail "shard $victim kept $kept frames"
log "shard $victim killed ($st, $reason) with $kept frames complete, no summary.json; releasing it"
scontrol release "${array}_$victim"
# A requeued job gets a begin time two minutes ahead; start it now (only saves time).
scontrol update jobid="${array}_$victim" StartTime=now || log "could not move its start time"

# --- 7. wait for everything, then compare --------------------------------------------------
while [[ -n "$(squeue -h -j "$array,$merge" -o %i 2>/dev/null)" ]]; do
    ((SECONDS < deadline)) || fail "jobs not done in time: $(squeue -h -j "$array,$merge" -o '%i %T %r' | tr '\n' ';')"
    sleep 1
done
merge_state=$(scontrol show job "$merge" 2>/dev/null | grep -o 'JobState=[A-Z_]*' || true)
merge_exit=$(scontrol show job "$merge" 2>/dev/null | grep -o ' ExitCode=[0-9:]*' || true)
[[ "$merge_state" == JobState=COMPLETED ]] || fail "merge job $merge: $merge_state$merge_exit"
for ((k = 0; k < shards; k++)); do
    s=$(scontrol show job "${array}_$k" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -n 1 || true)
    [[ "$s" == JobState=COMPLETED ]] || fail "shard $k: $s"
done
log "all shards and the merge completed"

n_local=0
for f in "$work"/local/bev/*.png "$work"/local/panels/*.png; do
    rel=${f#"$work/local/"}
    found=0
    for ((k = 0; k < shards; k++)); do
        if [[ -f "$out/$k/$rel" ]]; then
            found=$((found + 1))
            cmp -s "$f" "$out/$k/$rel" || fail "$out/$k/$rel differs from the local run's $rel"
        fi
    done
    ((found == 1)) || fail "$rel is in $found shards (expected exactly one)"
    n_local=$((n_local + 1))
done
n_shards=$(find "$out"/[0-9]*/bev "$out"/[0-9]*/panels -name '*.png' | wc -l)
((n_local == 2 * frames)) || fail "the local run wrote $n_local PNGs, expected $((2 * frames))"
((n_shards == n_local)) || fail "the shards hold $n_shards PNGs, the local run $n_local"
log "$n_local PNGs (bev/ and panels/) equal byte for byte"

cmp -s "$work/local/metrics.json" "$out/merged/metrics.json" ||
    fail "merged metrics.json differs from the local run's"
for key in .summary.miou .summary.ipm_miou .summary.frames .summary.labelled_frames .frame_names; do
    a=$(jq -c "$key" "$work/local/summary.json")
    b=$(jq -c "$key" "$out/merged/summary.json")
    [[ "$a" == "$b" && "$a" != null ]] || fail "summary.json $key: local $a, merged $b"
done
a=$(jq -c .network.miou "$work/local/metrics.json")
b=$(jq -c .network.miou "$out/merged/metrics.json")
[[ "$a" == "$b" && "$a" != null ]] || fail "metrics.json network.miou: local $a, merged $b"
log "merged metrics.json equals the local run's (mIoU $b)"

resumed=$(jq .resumed "$out/$victim/summary.json")
done_frames=$(jq .summary.frames "$out/$victim/summary.json")
((resumed == kept)) || fail "shard $victim resumed $resumed frames, $kept were complete when killed"
((done_frames > kept)) || fail "shard $victim: $done_frames frames, $kept kept: nothing was redone"
grep -q "restart 1" "$out"/logs/run_bev_"${array}"_"$victim".log ||
    fail "shard $victim's log shows no restart"
log "shard $victim: $kept frames kept across the kill (resumed), $((done_frames - kept)) redone, $done_frames in all"
