#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for the sharded-prep test and for
# trying tools/slurm/prep.sbatch without a real cluster: munged, slurmctld and
# slurmd with their configuration, state, spool and logs in one directory.
#
#   tools/slurm/local-cluster.sh start [DIR]   # prints `export SLURM_CONF=…`
#   tools/slurm/local-cluster.sh stop  [DIR]
#
# DIR defaults to cache/slurm. The controller listens on $SLURM_LOCAL_PORT
# (default 16817) and the node daemon on the port after it. Needs Debian's
# slurmctld, slurmd, slurm-client and munge (tools/setup-slurm.sh) and root, as
# the daemons run jobs as their own user.
# Processes are tracked by /proc (proctrack/linuxproc) and tasks are not
# confined (task/none), so no cgroup setup is needed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
ACTION="${1:-}"
DIR="$(mkdir -p "${2:-$ROOT/cache/slurm}" && cd "${2:-$ROOT/cache/slurm}" && pwd)"
CONF="$DIR/slurm.conf"
NODE="$(hostname -s)"

stop_pidfile() {
    local f="$1"
    if [ -f "$f" ]; then
        local pid
        pid="$(cat "$f")"
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
        rm -f "$f"
    fi
}

case "$ACTION" in
start)
    for cmd in munged slurmctld slurmd sbatch; do
        command -v "$cmd" >/dev/null || { echo "local-cluster: $cmd not found (run tools/setup-slurm.sh)" >&2; exit 1; }
    done
    [ "$(id -u)" = 0 ] || { echo "local-cluster: needs root (the daemons run jobs as their own user)" >&2; exit 1; }
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/munge" "$DIR/jobs"
    chmod 700 "$DIR/munge"
    if [ ! -f "$DIR/munge/munge.key" ]; then
        head -c 128 /dev/urandom > "$DIR/munge/munge.key"
        chmod 400 "$DIR/munge/munge.key"
    fi
    port="${SLURM_LOCAL_PORT:-16817}"
    cpus="$(nproc)"
    mem_mb="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
    cat > "$CONF" <<CONF
ClusterName=embedmatch-local
SlurmctldHost=$NODE
AuthType=auth/munge
AuthInfo=socket=$DIR/munge/munge.socket
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
MpiDefault=none
ReturnToService=2
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/slurmctld.log
SlurmdLogFile=$DIR/slurmd.log
SlurmctldPort=$port
SlurmdPort=$((port + 1))
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
SchedulerType=sched/backfill
DefMemPerCPU=$((mem_mb / cpus))
NodeName=$NODE CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=local Nodes=$NODE Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
    stop_pidfile "$DIR/munged.pid"
    munged --key-file="$DIR/munge/munge.key" --socket="$DIR/munge/munge.socket" \
        --pid-file="$DIR/munged.pid" --log-file="$DIR/munged.log" \
        --seed-file="$DIR/munge/munged.seed" --force
    export SLURM_CONF="$CONF"
    stop_pidfile "$DIR/slurmctld.pid"
    stop_pidfile "$DIR/slurmd.pid"
    slurmctld -f "$CONF" -i
    slurmd -f "$CONF"
    for _ in $(seq 100); do
        if sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
            echo "export SLURM_CONF=$CONF"
            exit 0
        fi
        sleep 0.2
    done
    echo "local-cluster: the node did not come up; see $DIR/slurmctld.log and $DIR/slurmd.log" >&2
    sinfo -N -l >&2 || true
    exit 1
    ;;
stop)
    stop_pidfile "$DIR/slurmd.pid"
    stop_pidfile "$DIR/slurmctld.pid"
    stop_pidfile "$DIR/munged.pid"
    ;;
*)
    echo "usage: $0 start|stop [DIR]" >&2
    exit 2
    ;;
esac
