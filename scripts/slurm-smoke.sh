#!/usr/bin/env bash
# Runs a small sharded Monte Carlo study and a sharded gain map through a real array-job
# engine in a temporary directory, merges the shards and compares the result byte for byte
# with the unsharded run.
#
#   scripts/slurm-smoke.sh           single-node Slurm (Debian's slurm-wlm, installed and
#                                    started here as root); falls back to xargs -P when
#                                    Slurm cannot be started
#   scripts/slurm-smoke.sh --xargs   xargs -P only, each task with the variables Slurm sets
#                                    for an array task (what CI runs)
#
# Environment: FLEXARM (the binary; default: build it with cargo), SHARDS (default 7),
# RUNS (default 700). Prints which engine ran.
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:-slurm}
shards=${SHARDS:-7}
runs=${RUNS:-700}
if [[ -z "${FLEXARM:-}" ]]; then
    cargo build --release --quiet --features cli --bin flexarm
    FLEXARM=$PWD/target/release/flexarm
fi
work=$(mktemp -d "${TMPDIR:-/tmp}/flexarm-smoke.XXXXXX")
started=()   # pids of the daemons this script started, stopped on exit
cleanup() {
    for pid in "${started[@]}"; do kill "$pid" 2>/dev/null || true; done
    rm -rf "$work"
}
trap cleanup EXIT

# A short scenario: fig5-bench over 2 s.
"$FLEXARM" scenario fig5-bench | sed 's/^t_end = .*/t_end = 2.0/; s/^output_dt = .*/output_dt = 0.05/' >"$work/study.toml"
mc=(montecarlo "$work/study.toml" --runs "$runs" --seed 2024 --threads 1)
gm=(gain-map "$work/study.toml" --k1 1:30:6 --k2 0.5:10:5 --threads 1)

"$FLEXARM" "${mc[@]}" --out "$work/mc-unsharded.csv" --summary "$work/mc-unsharded.json"
"$FLEXARM" "${gm[@]}" --out "$work/gm-unsharded.csv"

# One array task: the command each engine runs, the shard from the scheduler's variables.
cat >"$work/task.sh" <<TASK
#!/usr/bin/env bash
set -euo pipefail
"$FLEXARM" ${mc[*]} --shard auto --out "$work/mc-\$SLURM_ARRAY_TASK_ID.csv" --summary "$work/mc-\$SLURM_ARRAY_TASK_ID.json"
"$FLEXARM" ${gm[*]} --shard auto --out "$work/gm-\$SLURM_ARRAY_TASK_ID.csv"
TASK
chmod +x "$work/task.sh"

run_xargs() {
    engine="xargs -P 4 (Slurm array variables set per task)"
    seq 0 $((shards - 1)) | xargs -P 4 -I{} env \
        SLURM_ARRAY_JOB_ID=1 SLURM_ARRAY_TASK_ID={} SLURM_ARRAY_TASK_MIN=0 \
        SLURM_ARRAY_TASK_MAX=$((shards - 1)) SLURM_ARRAY_TASK_COUNT="$shards" SLURM_ARRAY_TASK_STEP=1 \
        "$work/task.sh"
}

start_slurm() {
    [[ $(id -u) == 0 ]] || return 1
    if ! command -v slurmctld >/dev/null; then
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm >/dev/null 2>&1 || return 1
    fi
    local host cpus
    host=$(hostname -s)
    cpus=$(nproc)
    mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge
    cat >/etc/slurm/slurm.conf <<CONF
ClusterName=smoke
SlurmctldHost=$host
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmUser=root
SlurmdUser=root
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
ReturnToService=2
NodeName=$host CPUs=$cpus State=UNKNOWN
PartitionName=smoke Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    if [[ ! -s /etc/munge/munge.key ]]; then
        mkdir -p /etc/munge
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null
    fi
    chown -R munge:munge /etc/munge /run/munge 2>/dev/null || true
    chmod 400 /etc/munge/munge.key
    local daemon
    for daemon in munged slurmctld slurmd; do
        pgrep -x "$daemon" >/dev/null && continue
        case $daemon in
            munged)
                runuser -u munge -- munged || munged --force || return 1
                started+=("$(pgrep -xn munged)")
                ;;
            *)
                # The Slurm daemons fork into the background: their pid is in the pid file
                # (a pgrep right after the start can see the parent that is about to exit).
                "$daemon" || return 1
                for _ in $(seq 50); do
                    [[ -s $work/$daemon.pid ]] && break
                    sleep 0.1
                done
                started+=("$(cat "$work/$daemon.pid")")
                ;;
        esac
    done
    for _ in $(seq 30); do
        sinfo -h -o %T 2>/dev/null | grep -qE 'idle|mixed|alloc' && return 0
        scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true
        sleep 1
    done
    return 1
}

run_slurm() {
    engine="Slurm $(sinfo -V | cut -d' ' -f2) (single node, sbatch --array=0-$((shards - 1)))"
    local job
    job=$(sbatch --parsable --array=0-$((shards - 1)) --cpus-per-task=1 --output="$work/slurm-%A_%a.out" \
        --chdir="$work" --wait "$work/task.sh") || { cat "$work"/slurm-*.out 2>/dev/null; return 1; }
    echo "slurm array job $job finished"
}

if [[ $mode == --xargs ]]; then
    run_xargs
elif start_slurm && run_slurm; then
    :
else
    echo "slurm-smoke: Slurm could not be started here; falling back to xargs -P" >&2
    run_xargs
fi

mc_shards=() gm_shards=()
for k in $(seq 0 $((shards - 1))); do
    mc_shards+=("$work/mc-$k.csv")
    gm_shards+=("$work/gm-$k.csv")
done
# Re-running a complete shard does nothing (resume).
SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_TASK_COUNT="$shards" "$FLEXARM" "${mc[@]}" --shard auto \
    --out "$work/mc-0.csv" 2>"$work/resume.txt"
grep -q "is complete" "$work/resume.txt"

"$FLEXARM" merge "$work/mc-merged.csv" "${mc_shards[@]}" --summary "$work/mc-merged.json"
"$FLEXARM" merge "$work/gm-merged.csv" "${gm_shards[@]}"
cmp "$work/mc-merged.csv" "$work/mc-unsharded.csv"
cmp "$work/mc-merged.json" "$work/mc-unsharded.json"
cmp "$work/gm-merged.csv" "$work/gm-unsharded.csv"
# A missing shard is refused with status 2.
status=0
"$FLEXARM" merge "$work/mc-short.csv" "${mc_shards[@]:1}" 2>/dev/null || status=$?
[[ $status == 2 ]]
echo "slurm-smoke: OK with $engine: $runs runs and a 6x5 gain map in $shards shards merge to the unsharded bytes"
