#!/usr/bin/env bash
# A throwaway Slurm cluster on this machine for tests: munged, slurmctld and N slurmd,
# each slurmd in its own network namespace ("host") with its own address on a private bridge that
# lives in a hub namespace the script also creates; nothing is added to the root namespace's
# network. Follows ../shared/notes/slurm.md (nsenter, not `ip netns exec`; bf_interval=1; one
# spool/pid per node; configless lookups avoided by SLURM_CONF).
#
#   slurm_cluster.sh up DIR TAG NODES    # TAG: short unique name (namespaces TAG-hub, TAG-n1..)
#   slurm_cluster.sh down DIR            # stops the daemons, deletes the namespaces and links
#   slurm_cluster.sh check               # exit 0 if Slurm, munge and namespaces are usable here
#
# After `up`: DIR/slurm.conf (export SLURM_CONF), DIR/env (SLURM_CONF=..., RDAR_SLURM_NETNS=...),
# client commands must run in the hub namespace: nsenter --net=/run/netns/TAG-hub sbatch ...
# Node i has address 10.199.0.i, the controller 10.199.0.254 (addresses exist only inside the
# namespaces created here).
set -euo pipefail

need() { command -v "$1" >/dev/null 2>&1 || { echo "missing $1"; return 1; }; }

check() {
  for c in munged mungekey slurmctld slurmd sbatch squeue scancel scontrol sinfo nsenter ip; do need "$c" || return 1; done
  [ "$(id -u)" -eq 0 ] || { echo "not root: cannot create network namespaces"; return 1; }
  local probe="rdarprobe$$"
  ip netns add "$probe" 2>/dev/null || { echo "cannot create network namespaces (ip netns add failed)"; return 1; }
  ip netns del "$probe"
  return 0
}

wait_for() {  # wait_for SECONDS CMD...: poll every 0.1 s
  local end=$(( $(date +%s) + $1 )); shift
  until "$@" >/dev/null 2>&1; do
    [ "$(date +%s)" -lt "$end" ] || return 1
    sleep 0.1
  done
}

up() {
  local dir=$1 tag=$2 nodes=$3
  mkdir -p "$dir"/{state,log}
  dir=$(cd "$dir" && pwd)
  echo "$tag" > "$dir/tag"; echo "$nodes" > "$dir/nodes"
  local hub="$tag-hub" host; host=$(hostname)
  ip netns add "$hub"
  ip -n "$hub" link set lo up
  ip -n "$hub" link add br0 type bridge
  ip -n "$hub" addr add 10.199.0.254/24 dev br0
  ip -n "$hub" link set br0 up
  for i in $(seq 1 "$nodes"); do
    local ns="$tag-n$i"
    ip netns add "$ns"
    ip -n "$ns" link set lo up
    ip link add "${tag}v$i" netns "$hub" type veth peer name eth0 netns "$ns"
    ip -n "$hub" link set "${tag}v$i" master br0 up
    ip -n "$ns" addr add "10.199.0.$i/24" dev eth0
    ip -n "$ns" link set eth0 up
  done
  # munge: own key, socket and pid file (never the machine's /run/munge).
  mkdir -p "$dir/munge"
  chown munge:munge "$dir/munge"; chmod 755 "$dir/munge"
  runuser -u munge -- mungekey -c -k "$dir/munge/munge.key" -b 1024
  runuser -u munge -- munged --socket="$dir/munge/munge.sock" --key-file="$dir/munge/munge.key" \
    --pid-file="$dir/munge/munged.pid" --log-file="$dir/munge/munged.log" --seed-file="$dir/munge/seed" --num-threads=2
  local nodelist="n[1-$nodes]"
  cat > "$dir/slurm.conf" <<CONF
ClusterName=rdartest
SlurmctldHost=$host(10.199.0.254)
SlurmctldPort=6817
SlurmdPort=6818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge/munge.sock
MpiDefault=none
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/backfill
SchedulerParameters=bf_interval=1
SlurmdParameters=config_overrides
ReturnToService=2
KillWait=15
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/state/slurmd-%n
SlurmdPidFile=$dir/state/slurmd-%n.pid
SlurmctldPidFile=$dir/state/slurmctld.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd-%n.log
SlurmctldDebug=info
SlurmdDebug=info
CONF
  for i in $(seq 1 "$nodes"); do
    echo "NodeName=n$i NodeHostname=$host NodeAddr=10.199.0.$i CPUs=8 RealMemory=8000 State=UNKNOWN" >> "$dir/slurm.conf"
    mkdir -p "$dir/state/slurmd-n$i"
  done
  echo "PartitionName=main Nodes=$nodelist Default=YES MaxTime=INFINITE State=UP" >> "$dir/slurm.conf"
  printf 'SLURM_CONF=%s\nRDAR_SLURM_NETNS=/run/netns/%s\n' "$dir/slurm.conf" "$hub" > "$dir/env"
  export SLURM_CONF=$dir/slurm.conf
  nsenter --net="/run/netns/$hub" slurmctld -i -f "$dir/slurm.conf"
  for i in $(seq 1 "$nodes"); do
    nsenter --net="/run/netns/$tag-n$i" slurmd -N "n$i" -f "$dir/slurm.conf"
  done
  # Up when every node is idle.
  if ! wait_for 60 bash -c "[ \"\$(nsenter --net=/run/netns/$hub sinfo -h -N -o %t | grep -c '^idle')\" -eq $nodes ]"; then
    echo "slurm_cluster: nodes did not become idle:" >&2
    nsenter --net="/run/netns/$hub" sinfo -N >&2 || true
    tail -n 20 "$dir"/log/*.log >&2 || true
    return 1
  fi
}

kill_pidfile() {  # kill_pidfile FILE: SIGTERM, wait up to 10 s, then SIGKILL
  local f=$1 pid
  [ -f "$f" ] || return 0
  pid=$(cat "$f" 2>/dev/null || true)
  [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 0
  kill -TERM "$pid" 2>/dev/null || true
  wait_for 10 bash -c "! kill -0 $pid" || kill -KILL "$pid" 2>/dev/null || true
}

down() {
  local dir=$1 tag nodes
  [ -f "$dir/tag" ] || return 0
  tag=$(cat "$dir/tag"); nodes=$(cat "$dir/nodes")
  for f in "$dir"/state/slurmd-*.pid; do kill_pidfile "$f"; done
  kill_pidfile "$dir/state/slurmctld.pid"
  kill_pidfile "$dir/munge/munged.pid"
  # Steps' processes that outlived their slurmd (should be none) go with their namespace's PIDs.
  for i in $(seq 1 "$nodes"); do
    for pid in $(ip netns pids "$tag-n$i" 2>/dev/null); do kill -KILL "$pid" 2>/dev/null || true; done
    ip netns del "$tag-n$i" 2>/dev/null || true
  done
  for pid in $(ip netns pids "$tag-hub" 2>/dev/null); do kill -KILL "$pid" 2>/dev/null || true; done
  ip netns del "$tag-hub" 2>/dev/null || true
  rm -f "$dir/tag"
}

case "${1:-}" in
  up) up "$2" "$3" "$4" ;;
  down) down "$2" ;;
  check) check ;;
  *) echo "usage: $0 up DIR TAG NODES | down DIR | check" >&2; exit 2 ;;
esac
