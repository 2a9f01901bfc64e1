#!/usr/bin/env bash
# Slurm end-to-end test: a one-node Slurm cluster on this machine flies a small campaign as a
# 4-task array job through scripts/slurm/submit.sh (scripts/slurm/campaign-array.sbatch, then
# scripts/slurm/merge-gate.sbatch after it), and the merged run must equal the same campaign
# flown as one process: every row of the runs tables, summary.parquet and comparisons.parquet.
#
#     sudo bash scripts/slurm-local-test.sh          # from the repository root (.ci/run does)
#
# Needs root on a Debian 12 machine without a Slurm cluster of its own (it refuses to run when a
# slurmctld or slurmd is already running): installs slurm-wlm and munge with apt-get when missing,
# creates the munge key if there is none, writes slurm.conf in Slurm's default config directory
# (/etc/slurm on Debian 12; an existing one that this script did not write is put back at exit),
# starts munged (as the munge user), slurmctld and slurmd, and stops every daemon it started, by
# PID, when it exits, whether it passed or not. Everything talks over 127.0.0.1. About 20 s once
# the packages are installed.
#
# Environment:
#   ADAPTMC        the adaptmc binary [default: target/release/adaptmc, built when missing]
#   ADAPTMC_VENV   a virtualenv with polars (scripts/check-interop.sh makes it)
#                  [default: target/interop-venv, created from scripts/interop-requirements.txt
#                  when it has no polars]
#   KEEP=1         keep the temporary directory (campaign, runs, job output) even on success
#
# Prints "slurm-local-test: PASS ..." and exits 0, or "slurm-local-test: FAIL: why" and exits 1.
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$SECONDS

say() { echo "slurm-local-test: $*"; }
failed=0
fail() {
    failed=1
    echo "slurm-local-test: FAIL: $*" >&2
    exit 1
}
elapsed() { echo "$((SECONDS - t0)) s"; }

[ "$(id -u)" = 0 ] || fail "must run as root (it installs packages and starts the Slurm and munge daemons)"
unset SLURM_CONF # Slurm's default config file, the one this script writes

# --- state for the cleanup ----------------------------------------------------------------
tmp=$(mktemp -d /tmp/adaptmc-slurm-test.XXXXXX)
started_munged=""  # PID of the munged this script started
ctld_pidfile=""    # pid files of the slurm daemons, once written in slurm.conf
slurmd_pidfile=""
conf=""            # the slurm.conf this script wrote
conf_backup=""     # where an earlier slurm.conf not written by this script was put aside
jobs_submitted=()

stop_pid() { # stop_pid NAME PID: SIGTERM, wait up to 10 s, then SIGKILL
    local name=$1 pid=$2
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 0
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 1 100); do
        kill -0 "$pid" 2>/dev/null || { say "stopped $name (pid $pid)"; return 0; }
        sleep 0.1
    done
    say "$name (pid $pid) ignored SIGTERM: killing it"
    kill -9 "$pid" 2>/dev/null || true
}

cleanup() {
    local rc=$? pid
    set +e
    if [ ${#jobs_submitted[@]} -gt 0 ] && [ -n "$ctld_pidfile" ] && [ -s "$ctld_pidfile" ]; then
        # Jobs still queued or running (a timeout): cancel them before stopping the daemons.
        if [ -n "$(squeue -h -j "$(IFS=,; echo "${jobs_submitted[*]}")" 2>/dev/null)" ]; then
            say "cancelling jobs ${jobs_submitted[*]}"
            scancel "${jobs_submitted[@]}" 2>/dev/null
            for _ in $(seq 1 50); do
                [ -z "$(squeue -h -j "$(IFS=,; echo "${jobs_submitted[*]}")" 2>/dev/null)" ] && break
                sleep 0.2
            done
        fi
    fi
    [ -n "$slurmd_pidfile" ] && [ -s "$slurmd_pidfile" ] && stop_pid slurmd "$(cat "$slurmd_pidfile")"
    [ -n "$ctld_pidfile" ] && [ -s "$ctld_pidfile" ] && stop_pid slurmctld "$(cat "$ctld_pidfile")"
    # Job steps outlive a stopped slurmd; no Slurm process ran before this script started, so any
    # slurmstepd left is one of its jobs'.
    for pid in $(pgrep -x slurmstepd); do stop_pid slurmstepd "$pid"; done
    [ -n "$started_munged" ] && stop_pid munged "$started_munged"
    if [ -n "$conf_backup" ]; then mv -f "$conf_backup" "$conf"; fi
    if [ "$rc" -ne 0 ]; then
        [ "$failed" = 1 ] || echo "slurm-local-test: FAIL: exit code $rc (see the messages above)" >&2
        for f in /var/log/slurm/adaptmc-test-slurmctld.log /var/log/slurm/adaptmc-test-slurmd.log; do
            [ -s "$f" ] && { echo "--- last lines of $f"; tail -n 15 "$f"; }
        done
        echo "slurm-local-test: files kept in $tmp" >&2
    elif [ "${KEEP:-0}" = 1 ]; then
        say "files kept in $tmp"
    else
        rm -rf "$tmp"
    fi
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# --- the adaptmc binary and a Python with polars -------------------------------------------
adaptmc=${ADAPTMC:-target/release/adaptmc}
if [ ! -e "$adaptmc" ]; then
    say "$adaptmc is missing: cargo build --release"
    cargo build --release --quiet
fi
[ -x "$adaptmc" ] || fail "no adaptmc binary at $adaptmc"
adaptmc=$(cd "$(dirname "$adaptmc")" && pwd)/$(basename "$adaptmc")
export ADAPTMC=$adaptmc

venv=${ADAPTMC_VENV:-target/interop-venv}
if ! "$venv/bin/python" -c 'import polars' 2>/dev/null; then
    say "no polars in $venv: installing scripts/interop-requirements.txt into it"
    [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check -r scripts/interop-requirements.txt
fi
python=$venv/bin/python

# --- packages --------------------------------------------------------------------------------
if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null &&
    command -v munged >/dev/null; then
    say "slurm-wlm and munge already installed ($(slurmctld -V))"
else
    say "installing slurm-wlm and munge with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq slurm-wlm munge >"$tmp/apt.log" 2>&1 || {
        tail -n 20 "$tmp/apt.log" >&2
        fail "apt-get install slurm-wlm munge failed"
    }
    say "installed $(slurmctld -V) in $(elapsed)"
fi
for d in slurmctld slurmd slurmstepd; do
    if pgrep -x "$d" >/dev/null; then
        fail "a $d is already running (pid $(pgrep -x "$d" | tr '\n' ' ')): this test needs a machine without a Slurm cluster of its own"
    fi
done

# --- munge -----------------------------------------------------------------------------------
key=/etc/munge/munge.key
if [ ! -s "$key" ]; then
    say "creating the munge key $key"
    mkdir -p /etc/munge
    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile="$key" --force
    elif command -v create-munge-key >/dev/null; then
        create-munge-key -f
    else
        dd if=/dev/urandom of="$key" bs=1 count=1024 status=none
    fi
fi
chown munge:munge /etc/munge "$key"
chmod 0700 /etc/munge
chmod 0400 "$key"
for d in /run/munge /var/lib/munge /var/log/munge; do
    mkdir -p "$d"
    chown munge:munge "$d"
done
chmod 0755 /run/munge
munge_pidfile=/run/munge/munged.pid
if pid=$(pgrep -x munged | head -n 1) && [ -n "$pid" ]; then
    say "munged already running (pid $pid): using it, and leaving it running"
else
    rm -f "$munge_pidfile"
    runuser -u munge -- munged --pid-file="$munge_pidfile"
    for _ in $(seq 1 50); do [ -s "$munge_pidfile" ] && break; sleep 0.1; done
    [ -s "$munge_pidfile" ] || fail "munged did not start (no $munge_pidfile; see /var/log/munge/munged.log)"
    started_munged=$(cat "$munge_pidfile")
    say "started munged (pid $started_munged)"
fi
munge -n | unmunge >/dev/null || fail "munge cannot encode and decode a credential"

# --- slurm.conf in Slurm's default config directory ------------------------------------------
# The default is compiled into libslurm ($sysconfdir/slurm.conf; /run/slurm/conf/ is the cache of
# config-less mode): read it from there, or take Debian's /etc/slurm.
conf=""
for lib in $(ldd "$(command -v sinfo)" | awk '/libslurm/ { print $3 }'); do
    conf=$(grep -ao '/[[:alnum:]/_.-]*/slurm\.conf' "$lib" | grep -v '^/run/' | head -n 1) || true
    [ -n "$conf" ] && break
done
conf=${conf:-/etc/slurm/slurm.conf}
marker="# written by scripts/slurm-local-test.sh of adaptmc"
if [ -e "$conf" ] && ! grep -qF "$marker" "$conf"; then
    conf_backup=$conf.adaptmc-test-backup
    cp -p "$conf" "$conf_backup"
    say "put the existing $conf aside (restored at exit)"
fi
host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(awk '/^MemTotal:/ { printf "%d", $2 / 1024 * 0.95 }' /proc/meminfo)
spool=/var/lib/slurm/adaptmc-test
ctld_pidfile=/run/adaptmc-test-slurmctld.pid
slurmd_pidfile=/run/adaptmc-test-slurmd.pid
rm -rf "$spool" # a clean start: no jobs of an earlier run in the state
mkdir -p "$(dirname "$conf")" "$spool/ctld" "$spool/d" /var/log/slurm
rm -f "$ctld_pidfile" "$slurmd_pidfile"
cat >"$conf" <<EOF
$marker
# A one-node cluster for that test. It is rewritten each time the test runs.
ClusterName=adaptmc-test
SlurmctldHost=$host(127.0.0.1)
AuthType=auth/munge
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
StateSaveLocation=$spool/ctld
SlurmdSpoolDir=$spool/d
SlurmctldPidFile=$ctld_pidfile
SlurmdPidFile=$slurmd_pidfile
SlurmctldLogFile=/var/log/slurm/adaptmc-test-slurmctld.log
SlurmdLogFile=/var/log/slurm/adaptmc-test-slurmd.log
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
say "wrote $conf: node $host, $cpus CPUs, $mem_mb MB"

# --- slurmctld, slurmd, and the node idle ----------------------------------------------------
: >/var/log/slurm/adaptmc-test-slurmctld.log
: >/var/log/slurm/adaptmc-test-slurmd.log
slurmctld || fail "slurmctld did not start (see /var/log/slurm/adaptmc-test-slurmctld.log)"
for _ in $(seq 1 50); do [ -s "$ctld_pidfile" ] && break; sleep 0.1; done
[ -s "$ctld_pidfile" ] || fail "slurmctld wrote no pid file $ctld_pidfile"
say "started slurmctld (pid $(cat "$ctld_pidfile"))"
slurmd || fail "slurmd did not start (see /var/log/slurm/adaptmc-test-slurmd.log)"
for _ in $(seq 1 50); do [ -s "$slurmd_pidfile" ] && break; sleep 0.1; done
[ -s "$slurmd_pidfile" ] || fail "slurmd wrote no pid file $slurmd_pidfile"
say "started slurmd (pid $(cat "$slurmd_pidfile"))"
state=""
for _ in $(seq 1 60); do # 30 s
    state=$(sinfo -h -n "$host" -o %t 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 0.5
done
if [ "$state" != idle ]; then
    scontrol show node "$host" 2>&1 | sed 's/^/    /' >&2 || true
    fail "node $host is not idle 30 s after slurmd started (sinfo says '${state:-nothing}')"
fi
say "node $host idle after $(elapsed)"

# --- the campaign ----------------------------------------------------------------------------
# Small and quick (34 scenarios x 3 controllers of 10 s, 8 or 9 a shard), with a gate rule
# that needs no baseline. The run arguments below override its samples and seed, so the test
# also checks that submit.sh passes them to every task.
campaign=$tmp/slurm-local.toml
cat >"$campaign" <<'EOF'
[campaign]
name = "slurm-local"
samples = 30
seed = 4242
sampler = "sobol"
confidence = 0.95
nightly = false

[sim]
duration_s = 10.0
dt_s = 0.001
integrator = "rk4"

[plant]
preset = "gtm-pitch"

[[controller]]
name = "mrac"
preset = "mrac"

[[controller]]
name = "ocm-cov"
preset = "ocm-cov"

[[controller]]
name = "ocm-norm"
preset = "ocm-norm"

[dispersion]
theta_star_scale = { dist = "uniform", low = 0.5, high = 1.5 }
delay_ms = { dist = "uniform", low = 0.0, high = 120.0 }
step_rad = { dist = "uniform", low = 0.02, high = 0.15 }

[command]
kind = "step"

[failure]
require_bounded = true
max_abs_theta_error_rad = 0.05

[[gate]]
name = "covariance law: failure rate below 15 % at 90 %"
controller = "ocm-cov"
metric = "failure_rate"
max = 0.15
confidence = 0.9
EOF
"$adaptmc" validate "$campaign" >/dev/null || fail "the test campaign does not validate"
samples=34
seed=77
run_args=(--samples "$samples" --seed "$seed")

# --- submit and wait -------------------------------------------------------------------------
shards=4
sharded=$tmp/slurm-run
logs=$tmp/logs
out=$(ADAPTMC_SLURM_LOGS=$logs scripts/slurm/submit.sh "$campaign" "$sharded" "$shards" "${run_args[@]}") ||
    fail "scripts/slurm/submit.sh failed"
read -r array merge <<<"$out"
if [ -z "$array" ] || [ -z "$merge" ]; then fail "submit.sh printed '$out', not two job ids"; fi
jobs_submitted=("$array" "$merge")
say "submitted array job $array ($shards tasks) and merge+gate job $merge"

deadline=$((SECONDS + 90))
while :; do
    queued=$(squeue -h -j "$array,$merge" -o '%i %T' 2>/dev/null || true)
    [ -z "$queued" ] && break
    if [ "$SECONDS" -ge "$deadline" ]; then
        awk '{ print "    " $0 }' <<<"$queued" >&2
        fail "jobs $array and $merge still queued or running after 90 s"
    fi
    sleep 0.5
done
say "jobs done after $(elapsed)"

# --- did Slurm run it? -----------------------------------------------------------------------
# The jobs' states (scontrol remembers finished jobs for MinJobAge, 300 s; there is no sacct).
states=$(scontrol -o show job "$array" 2>/dev/null | grep -o 'JobState=[A-Z_]* .*ExitCode=[0-9:]*' |
    sed 's/JobState=\([A-Z_]*\).*ExitCode=\([0-9:]*\)/\1 \2/' || true)
[ "$(grep -c '^COMPLETED 0:0$' <<<"$states")" = "$shards" ] ||
    fail "the array tasks did not all complete with exit 0: $(tr '\n' ';' <<<"$states")"
mstate=$(scontrol -o show job "$merge" 2>/dev/null | grep -o 'JobState=[A-Z_]*' || true)
mexit=$(scontrol -o show job "$merge" 2>/dev/null | grep -o ' ExitCode=[0-9:]*' || true)
for k in $(seq 0 $((shards - 1))); do
    f=$logs/adaptmc-shard-${array}_$k.out
    [ -s "$f" ] || fail "no output of array task $k ($f)"
    grep -q "task $k done" "$f" || { cat "$f" >&2; fail "array task $k did not finish its shard (see $f)"; }
done
mlog=$logs/adaptmc-merge-$merge.out
[ -s "$mlog" ] || fail "no output of the merge+gate job ($mlog)"
echo "--- $mlog"
sed 's/^/    /' "$mlog"
if [ "$mstate" != JobState=COMPLETED ] || [ "$mexit" != " ExitCode=0:0" ]; then
    fail "merge+gate job $merge: $mstate$mexit (see $mlog)"
fi
grep -q 'adaptmc gate exited 0' "$mlog" || fail "the gate did not pass (see $mlog)"
grep -q 'failures="0" errors="0"' "$sharded/gate.xml" 2>/dev/null || fail "no passing JUnit file $sharded/gate.xml"

"$adaptmc" status "$sharded" || fail "adaptmc status $sharded exited $? (0 is complete and intact)"
# (beside them, adaptmc's .K-of-N.lock files)
expected=$(for k in $(seq 0 $((shards - 1))); do echo "$k-of-$shards.json"; done)
actual=$(find "$sharded/shards" -mindepth 1 -maxdepth 1 -name '*.json' -printf '%f\n' 2>/dev/null | sort -n)
[ "$actual" = "$expected" ] ||
    fail "$sharded/shards/ holds '$(tr '\n' ' ' <<<"$actual")', not the manifests of shards 0..$((shards - 1)) of $shards"
say "Slurm flew $shards shards: all tasks COMPLETED 0:0, merge+gate passed, status complete"

# --- the same campaign in one process, and the comparison ------------------------------------
single=$tmp/single-run
"$adaptmc" run "$campaign" --out "$single" --quiet "${run_args[@]}" || fail "the single-process run failed"
other=$tmp/other-seed-run
"$adaptmc" run "$campaign" --out "$other" --quiet --samples "$samples" --seed $((seed + 1)) ||
    fail "the other-seed run failed"

cat >"$tmp/compare.py" <<'EOF'
"""compare.py A B: the run directories A and B hold the same results.

Every row of their runs tables (all runs/*.parquet, sorted by scenario and controller), and
summary.parquet and comparisons.parquet, compared exactly. The one column left out is run_id,
which is the run directory's name. The manifests must agree on campaign, seed, samples,
controllers, runs and the campaign file's checksum (not on times, threads, shards or parts).
"""
import glob
import json
import sys

import polars as pl
from polars.testing import assert_frame_equal

a, b = sys.argv[1], sys.argv[2]
problems = []


def runs(d):
    files = sorted(glob.glob(f"{d}/runs/*.parquet"))
    if not files:
        raise SystemExit(f"no runs/*.parquet in {d}")
    return pl.concat([pl.read_parquet(f) for f in files], how="vertical")


def same(what, x, y):
    try:
        assert_frame_equal(x, y, check_exact=True)
        return True
    except AssertionError as e:
        problems.append(f"{what} differ: {str(e).splitlines()[0]}")
        return False


ma, mb = (json.load(open(f"{d}/manifest.json")) for d in (a, b))
for key in ("campaign", "seed", "samples", "controllers", "runs", "campaign_sha256", "status"):
    if ma.get(key) != mb.get(key):
        problems.append(f"manifest {key}: {ma.get(key)!r} != {mb.get(key)!r}")

ra, rb = runs(a), runs(b)
for d, r, m in ((a, ra, ma), (b, rb, mb)):
    if r.height != m["runs"]:
        problems.append(f"{d}: {r.height} rows in runs/, manifest says {m['runs']}")
    if r.select("scenario", "controller").is_duplicated().any():
        problems.append(f"{d}: a (scenario, controller) appears twice in runs/")
key = ["scenario", "controller"]
same("runs rows", ra.drop("run_id").sort(key), rb.drop("run_id").sort(key))
for table in ("summary", "comparisons"):
    ta = pl.read_parquet(f"{a}/{table}.parquet")
    tb = pl.read_parquet(f"{b}/{table}.parquet")
    drop = [c for c in ("run_id",) if c in ta.columns]
    same(f"{table}.parquet", ta.drop(drop), tb.drop(drop))

if problems:
    for p in problems:
        print(f"  {p}")
    sys.exit(1)
print(f"  equal: {ra.height} runs rows x {ra.width} columns, summary, comparisons, manifest")
EOF

say "comparing the Slurm run with the single-process run"
"$python" "$tmp/compare.py" "$sharded" "$single" || fail "the merged Slurm run differs from the single-process run"
# The comparison must be able to fail: a run with another seed has to differ.
if "$python" "$tmp/compare.py" "$sharded" "$other" >"$tmp/other.txt" 2>&1; then
    fail "the comparison found a run with another seed equal: it checks nothing"
fi
say "and, as it should, the comparison tells a run with seed $((seed + 1)) apart:"
sed 's/^/  /' "$tmp/other.txt"

say "PASS: $shards Slurm array tasks + merge+gate job equal one process ($(elapsed))"
