#!/usr/bin/env bash
# Installs what the Slurm test of sharded prep needs (Debian's slurmctld, slurmd,
# slurm-client and munge). The test brings its own single-node cluster up and
# down (tools/slurm/local-cluster.sh); nothing is started here. Idempotent;
# without root or apt it says so and the test is reported as skipped.
set -euo pipefail
need=()
command -v sbatch >/dev/null && command -v sinfo >/dev/null || need+=(slurm-client)
[ -x /usr/sbin/slurmctld ] || need+=(slurmctld)
[ -x /usr/sbin/slurmd ] || need+=(slurmd)
[ -x /usr/sbin/munged ] || need+=(munge)
if [ ${#need[@]} -eq 0 ]; then
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "setup-slurm: needs root and apt-get to install ${need[*]}" >&2
    exit 1
fi
apt-get update -qq >&2
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd slurm-client munge >&2
# The packages start their own daemons with the system configuration; the test
# runs its own, so stop these where a service manager started them.
for svc in slurmctld slurmd munge; do
    if command -v service >/dev/null; then service "$svc" stop >/dev/null 2>&1 || true; fi
done
