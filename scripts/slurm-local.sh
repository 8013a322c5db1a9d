#!/usr/bin/env bash
# Starts a one-node Slurm cluster on this machine (Debian's slurm-wlm and munge, as root), for
# the Slurm test in CI and for trying `savo-sweep slurm` without a cluster. Installs the packages
# when absent. Idempotent: does nothing when `sinfo` already answers.
#   scripts/slurm-local.sh        start (or check) the cluster
#   scripts/slurm-local.sh stop   stop its daemons
set -euo pipefail

STATE=/var/lib/savo-slurm
if [[ "${1:-}" == stop ]]; then
    pkill -x slurmd || true
    pkill -x slurmctld || true
    exit 0
fi
node_up() {
    pgrep -x slurmd >/dev/null && pgrep -x slurmctld >/dev/null &&
        timeout 5 sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mix|mixed|alloc|allocated)'
}
if command -v sinfo >/dev/null && node_up; then
    exit 0
fi
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    "$(dirname "$0")/debian-install.sh" slurm-local.sh "install Debian's slurm-wlm and munge" \
        slurm-wlm munge
fi

# munge: the key, then the daemon (--force: run as root, as these machines do).
mkdir -p /etc/munge /var/lib/munge /var/log/munge /run/munge
if [[ ! -s /etc/munge/munge.key ]]; then
    dd if=/dev/urandom bs=1 count=128 of=/etc/munge/munge.key status=none
fi
chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge
chmod 400 /etc/munge/munge.key
if ! pgrep -x munged >/dev/null; then
    runuser -u munge -- munged --force 2>/dev/null || munged --force
fi

# One node with this machine's cores and memory; cons_tres so that several array tasks share it.
host=$(hostname -s)
# slurmctld must resolve its own host name.
getent hosts "$host" >/dev/null || echo "127.0.0.1 $host" >> /etc/hosts
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
mkdir -p /etc/slurm "$STATE"/{ctld,d} /var/log/slurm
cat > /etc/slurm/slurm.conf <<CONF
ClusterName=savo
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
# cgroup.conf absent: Slurm picks the cgroup version these machines mount.
rm -f /etc/slurm/cgroup.conf
pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
for _ in $(seq 30); do
    if node_up; then
        exit 0
    fi
    sleep 1
done
echo "slurm-local: the node did not come up; see /var/log/slurm/" >&2
sinfo >&2 || true
exit 1
