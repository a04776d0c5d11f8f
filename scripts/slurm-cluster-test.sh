#!/usr/bin/env bash
# A real one-node Slurm cluster on loopback, a sweep run on it as a job array, and the same
# sweep run locally: the two results folders must agree (`cshell-batch compare`: every
# metrics.json and deployed.json equal apart from times and the machine record).
#
#   scripts/slurm-cluster-test.sh [SWEEP.toml]      (default jobs/sweeps/dome02-angles.toml)
#
# Installs Debian's slurm-wlm and munge when they are missing (needs root and the package
# registry), starts munged, slurmctld and slurmd from a private state folder with their own
# socket and ports, and stops exactly the processes it started, by PID, however it ends.
# The binary is $CSHELL_BATCH, else target/debug/cshell-batch (built here when missing).
# Recipe: docs/design/SLURM.md; usage: docs/slurm.md. `.ci/run` runs this script under a time limit.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
SWEEP=${1:-jobs/sweeps/dome02-angles.toml}
TASKS=${TASKS:-4}

fail() {
    echo "slurm-cluster-test: FAILED: $*" >&2
    exit 1
}

if [ -z "${CSHELL_BATCH:-}" ]; then
    CSHELL_BATCH=$ROOT/target/debug/cshell-batch
    [ -x "$CSHELL_BATCH" ] || cargo build --quiet --bin cshell-batch
fi
[ -x "$CSHELL_BATCH" ] || fail "no cshell-batch binary at $CSHELL_BATCH"

# --- packages ---------------------------------------------------------------------------------
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    [ "$(id -u)" = 0 ] || fail "slurm-wlm and munge are not installed and this is not root"
    echo "== installing slurm-wlm and munge from the Debian packages"
    timeout 600 apt-get update -qq >/dev/null || fail "apt-get update did not finish"
    DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq --no-install-recommends \
        slurm-wlm munge >/dev/null || fail "apt-get install slurm-wlm munge did not finish"
fi
id munge >/dev/null 2>&1 || fail "the munge user is missing (the munge package creates it)"
# The daemons run as root here and munged as the munge user: that takes root.
[ "$(id -u)" = 0 ] || fail "starting the cluster needs root (munged runs as the munge user, slurmd as root)"

# --- state folder, configuration --------------------------------------------------------------
DIR=$(mktemp -d /tmp/cshell-slurm.XXXXXX)
chmod 755 "$DIR"
PIDS=()
cleanup() {
    local status=$?
    # Tasks still running (a timeout) would outlive slurmd and keep the cores busy.
    if [ -n "${SLURM_CONF:-}" ] && [ "${#PIDS[@]}" -ge 2 ]; then
        scancel --quiet --name=cshell-batch 2>/dev/null || true
        sleep 1
    fi
    for pid in "${PIDS[@]}"; do
        kill "$pid" 2>/dev/null || true
    done
    for pid in "${PIDS[@]}"; do
        # Daemons end within a second or two of SIGTERM; do not wait for ever.
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
    done
    if [ "$status" = 0 ]; then rm -rf "$DIR"; else echo "state and logs kept in $DIR" >&2; fi
}
trap cleanup EXIT

MUNGE_DIR=$DIR/munge
mkdir -p "$MUNGE_DIR" "$DIR/state" "$DIR/spool"
chown munge:munge "$MUNGE_DIR"
chmod 755 "$MUNGE_DIR" # munged wants its socket folder searchable by all
SOCKET=$MUNGE_DIR/munge.socket
# Ports away from a system Slurm's 6817/6818 (override when taken).
CTLD_PORT=${CTLD_PORT:-16817}
SLURMD_PORT=${SLURMD_PORT:-16818}
cat >"$DIR/slurm.conf" <<EOF
ClusterName=cshelltest
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldLogFile=$DIR/slurmctld.log
SlurmdLogFile=$DIR/slurmd.log
MailProg=/bin/true
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 RealMemory=2000 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$DIR/slurm.conf

wait_until() { # seconds, description, command... (the last daemon started must stay alive)
    local seconds=$1 what=$2
    shift 2
    for _ in $(seq $((seconds * 5))); do
        if "$@" >/dev/null 2>&1; then return 0; fi
        kill -0 "${PIDS[-1]}" 2>/dev/null || fail "$what exited while starting (logs in $DIR; a port taken? CTLD_PORT / SLURMD_PORT choose others)"
        sleep 0.2
    done
    fail "$what did not come up within ${seconds} s (logs in $DIR)"
}

# --- munged, slurmctld, slurmd ----------------------------------------------------------------
echo "== starting munged, slurmctld and slurmd in $DIR"
as_munge() { setpriv --reuid=munge --regid=munge --init-groups "$@"; }
as_munge mungekey --create --keyfile="$MUNGE_DIR/munge.key" >/dev/null 2>&1 ||
    as_munge dd if=/dev/urandom of="$MUNGE_DIR/munge.key" bs=1024 count=1 status=none
chmod 600 "$MUNGE_DIR/munge.key"
# setpriv execs munged, so $! is munged's own PID (a shell function here would record a
# subshell's instead and leave munged running).
setpriv --reuid=munge --regid=munge --init-groups munged -F --socket="$SOCKET" --key-file="$MUNGE_DIR/munge.key" \
    --pid-file="$MUNGE_DIR/munged.pid" --log-file="$MUNGE_DIR/munged.log" \
    --seed-file="$MUNGE_DIR/munged.seed" 2>"$MUNGE_DIR/munged.err" &
PIDS+=($!)
wait_until 10 "munged" test -S "$SOCKET"
munge -S "$SOCKET" -n | unmunge -S "$SOCKET" >/dev/null || fail "munge cannot encode and decode a credential"

slurmctld -D -f "$SLURM_CONF" >"$DIR/slurmctld.out" 2>&1 &
PIDS+=($!)
wait_until 30 "slurmctld" sh -c 'scontrol ping | grep -q UP'
slurmd -D -N localhost -f "$SLURM_CONF" >"$DIR/slurmd.out" 2>&1 &
PIDS+=($!)
wait_until 30 "slurmd (node localhost idle)" sh -c '[ "$(sinfo -h -n localhost -o %T)" = idle ]'
echo "   cluster up: $(sinfo -h -o '%P %D %T %c CPUs')"

# --- the sweep on the cluster and locally -----------------------------------------------------
echo "== $SWEEP as a job array of $TASKS tasks"
started=$(date +%s%N)
"$CSHELL_BATCH" slurm "$SWEEP" --out "$DIR/cluster" --tasks "$TASKS" --wait --timeout 600 ||
    fail "the job array did not finish every job (task logs in $DIR/cluster/.slurm/logs)"
cluster_ms=$((($(date +%s%N) - started) / 1000000))
echo "== $SWEEP locally"
started=$(date +%s%N)
"$CSHELL_BATCH" run "$SWEEP" --out "$DIR/local" --jobs 2 >"$DIR/local.log" 2>&1 ||
    fail "the local run of $SWEEP failed"
local_ms=$((($(date +%s%N) - started) / 1000000))
echo "== comparing the cluster's results with the local ones"
"$CSHELL_BATCH" compare "$DIR/local" "$DIR/cluster" || fail "the cluster's results differ from the local run's"
"$CSHELL_BATCH" table "$DIR/cluster" >/dev/null || fail "cshell-batch table cannot read the cluster's results"
echo "slurm-cluster-test: ok ($(find "$DIR/cluster" -name metrics.json | wc -l) jobs; array ${cluster_ms} ms, local run ${local_ms} ms)"
