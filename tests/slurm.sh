#!/usr/bin/env bash
# `beamrad farm slurm` on a real Slurm, on this one machine: munged, slurmctld and slurmd are
# started here (as root), with their configuration, keys, sockets, state and logs in a
# temporary folder and ports free at the time, then a 4-tile farm of a small scene must
# assemble into the image of a single-process render, bit for bit, and a farm whose tiles all
# fail must say which. The daemons are stopped by their pids on exit, whatever happens.
#
# Skips (one line, exit 0) only when the daemons cannot be started: not root, Slurm or munge
# not installed (scripts/install-deps.sh --test installs them), or a daemon that does not come
# up. BEAMRAD names the binary to test (default target/release/beamrad); KEEP_SLURM_TMP=1
# keeps the temporary folder (configuration, logs, the farm's work folders) for a look.
set -euo pipefail

# In a PID namespace of its own (when it can have one) the test is its processes' init: when
# it ends, the kernel ends whatever it started and the clean-up missed (a job step, a render).
if [ -z "${BEAMRAD_SLURM_TEST_NS:-}" ] && [ "$(id -u)" -eq 0 ] \
  && unshare --pid --fork --mount --mount-proc true 2>/dev/null; then
  BEAMRAD_SLURM_TEST_NS=1 exec unshare --pid --fork --mount --mount-proc bash "$0" "$@"
fi

root=$(cd "$(dirname "$0")/.." && pwd)
beamrad=$(realpath "${BEAMRAD:-$root/target/release/beamrad}")
[ -x "$beamrad" ] || { echo "slurm.sh: no beamrad binary at $beamrad (set BEAMRAD)" >&2; exit 1; }
start=$SECONDS

skip() {
  echo "slurm.sh: skipped: $*"
  exit 0
}

[ "$(id -u)" -eq 0 ] || skip "the Slurm daemons run as root here, and this is not root"
for c in munged munge unmunge slurmctld slurmd sbatch scontrol sinfo squeue scancel; do
  command -v "$c" >/dev/null || skip "$c is not installed (scripts/install-deps.sh --test)"
done

tmp=$(mktemp -d)
# munged refuses a socket in a folder that not everyone may enter.
chmod 755 "$tmp"
export SLURM_CONF=$tmp/slurm.conf
munged_pid= ctld_pid= slurmd_pid=

stop() {
  local pid=$1 name=$2
  [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 0
  kill "$pid" 2>/dev/null || true
  for _ in $(seq 50); do
    kill -0 "$pid" 2>/dev/null || { wait "$pid" 2>/dev/null || true; return 0; }
    sleep 0.2
  done
  echo "slurm.sh: $name (pid $pid) ignored SIGTERM; killing it" >&2
  kill -9 "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
}

cleanup() {
  local status=$?
  set +e
  if [ -n "$ctld_pid" ] && kill -0 "$ctld_pid" 2>/dev/null; then
    scancel --quiet --full "--user=$(id -un)" 2>/dev/null
    for _ in $(seq 50); do
      [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break
      sleep 0.2
    done
  fi
  stop "$slurmd_pid" slurmd
  stop "$ctld_pid" slurmctld
  stop "$munged_pid" munged
  if [ "$status" -ne 0 ]; then
    for log in "$tmp"/*.log "$tmp"/shared/*farm/logs/*.log; do
      [ -f "$log" ] || continue
      echo "---- $log (last lines)" >&2
      tail -n 20 "$log" >&2
    done
  fi
  [ -n "${KEEP_SLURM_TMP:-}" ] && echo "kept $tmp" >&2 || rm -rf "$tmp"
  exit "$status"
}
trap cleanup EXIT
# As a namespace's init the shell ignores signals it has no handler for.
trap 'exit 130' INT TERM

# A TCP port no socket uses now (bound or connected, IPv4 or IPv6).
free_port() {
  local used=" " local_address p
  while read -r _ local_address _; do
    used+="$((16#${local_address##*:})) "
  done < <(tail -q -n +2 /proc/net/tcp /proc/net/tcp6 2>/dev/null)
  while :; do
    p=$((20000 + RANDOM % 40000))
    [[ $used == *" $p "* ]] || { echo "$p"; return; }
  done
}

# Started in the foreground (-F, -D) and sent to the background, so that $! is the daemon.
mkdir -p "$tmp/munge"
chmod 700 "$tmp/munge"
head -c 1024 /dev/urandom >"$tmp/munge/munge.key"
chmod 400 "$tmp/munge/munge.key"
socket=$tmp/munge.socket
munged -F --socket="$socket" --key-file="$tmp/munge/munge.key" --pid-file="$tmp/munged.pid" \
  --seed-file="$tmp/munge/munged.seed" --log-file="$tmp/munged.log" >/dev/null 2>&1 &
munged_pid=$!
for _ in $(seq 50); do
  munge -n -S "$socket" 2>/dev/null | unmunge -S "$socket" >/dev/null 2>&1 && break
  kill -0 "$munged_pid" 2>/dev/null || skip "munged did not start: $(tail -n 1 "$tmp/munged.log")"
  sleep 0.2
done
munge -n -S "$socket" | unmunge -S "$socket" >/dev/null 2>&1 || skip "munged does not answer on $socket"

node=$(hostname -s 2>/dev/null || uname -n)
node=${node%%.*}
# What slurmd itself finds, so that the node is not drained for claiming more than it has.
hw=$(slurmd -C 2>/dev/null | head -n 1)
cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$hw")
memory=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$hw")
: "${cpus:=$(nproc)}" "${memory:=$(awk '/^MemTotal/ { print int($2 / 1024) }' /proc/meminfo)}"

write_conf() {
  cat >"$SLURM_CONF" <<EOF
ClusterName=beamradtest
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$1
SlurmdPort=$2
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
# Dependencies are looked at again every sched_interval seconds (default 60): a minute more
# for each of the farm's two.
SchedulerParameters=sched_interval=1
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
}

# A port taken between choosing it and binding it makes a daemon exit: choose again.
mkdir -p "$tmp/state" "$tmp/spool"
for attempt in 1 2 3; do
  write_conf "$(free_port)" "$(free_port)"
  failed=slurmctld
  slurmctld -D -f "$SLURM_CONF" >"$tmp/slurmctld.out" 2>&1 &
  ctld_pid=$!
  for _ in $(seq 100); do
    scontrol ping 2>/dev/null | grep -q 'is UP' && break
    kill -0 "$ctld_pid" 2>/dev/null || break
    sleep 0.2
  done
  if ! scontrol ping 2>/dev/null | grep -q 'is UP'; then
    stop "$ctld_pid" slurmctld
    ctld_pid=
    continue
  fi
  failed=slurmd
  slurmd -D -f "$SLURM_CONF" -N "$node" >"$tmp/slurmd.out" 2>&1 &
  slurmd_pid=$!
  for _ in $(seq 100); do
    [ "$(sinfo -h -n "$node" -o %T 2>/dev/null)" = idle ] && break
    kill -0 "$slurmd_pid" 2>/dev/null || break
    sleep 0.2
  done
  [ "$(sinfo -h -n "$node" -o %T 2>/dev/null)" = idle ] && break
  stop "$slurmd_pid" slurmd
  stop "$ctld_pid" slurmctld
  slurmd_pid= ctld_pid=
done
[ -n "$slurmd_pid" ] || skip "$failed did not start: $(grep -v '^$' "$tmp/$failed.out" | tail -n 1)"
echo "slurm.sh: slurmctld and slurmd up on $node ($cpus CPUs, $memory MB) in $((SECONDS - start)) s"

# The daemons, once up, must run a job: from here on a failure fails the test.
sbatch --wait --quiet -o "$tmp/hello.log" --wrap 'hostname' >/dev/null
[ -s "$tmp/hello.log" ] || { echo "slurm.sh: a trivial job wrote nothing" >&2; exit 1; }

work=$tmp/shared
mkdir -p "$work"
settings=(--set render.width=64 --set render.height=48 --set render.spp=1
  --set integrator.volume_photons=20000 --set integrator.surface_photons=10000
  --set integrator.final_gather=8)
scene=$root/scenes/smoky-box.toml
"$beamrad" render "$scene" "${settings[@]}" -o "$work/single.pfm" --quiet

"$beamrad" farm slurm "$scene" "${settings[@]}" --tiles 4 -o "$work/farm.pfm" --time 10 --wait \
  | tee "$tmp/farm.out"
cmp "$work/single.pfm" "$work/farm.pfm"
echo "slurm.sh: the farm's 4 tiles assembled into the single render, bit for bit"

# Every tile fails with bad input (a maps file that is not one): not retried, each named
# with its job id; the farm exits 1.
echo "not a maps file" >"$work/bad.bpm"
set +e
"$beamrad" farm slurm "$scene" "${settings[@]}" --tiles 4 -o "$work/bad.pfm" --maps "$work/bad.bpm" \
  --work-dir "$work/bad-farm" --wait >"$tmp/bad.out" 2>"$tmp/bad.err"
status=$?
set -e
array=$(sed -n 's/^render *job \([0-9]*\):.*/\1/p' "$tmp/bad.out")
[ "$status" -eq 1 ] || { echo "slurm.sh: the failed farm exited $status, not 1" >&2; cat "$tmp/bad.err" >&2; exit 1; }
for i in 0 1 2 3; do
  grep -q "tile $i/4 missing: job ${array}_$i " "$tmp/bad.err" \
    || { echo "slurm.sh: tile $i's job ${array}_$i is not named:" >&2; cat "$tmp/bad.err" >&2; exit 1; }
done
if grep -q retry "$work/bad-farm/logs/"render-*.log; then
  echo "slurm.sh: a tile that failed with bad input was retried" >&2
  exit 1
fi
[ ! -e "$work/bad.pfm" ]
echo "slurm.sh: the failed farm named its 4 tiles' jobs; passed in $((SECONDS - start)) s"
