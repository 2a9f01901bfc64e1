#!/usr/bin/env bash
# Submit a sharded adaptmc campaign to Slurm: an array job of SHARDS tasks, one shard each
# (scripts/slurm/campaign-array.sbatch), then a merge+gate job that runs after the whole array has
# succeeded (scripts/slurm/merge-gate.sbatch, --dependency=afterok).
#
#     scripts/slurm/submit.sh CAMPAIGN DIR SHARDS [run args...]
#     scripts/slurm/submit.sh campaigns/paper.toml /shared/results/paper-1 16 --samples 4000 --seed 3
#
# CAMPAIGN and DIR may be relative to the current directory; DIR must be on a file system every
# node sees, and must not hold another run. The run args go to every task identically. The jobs
# start in the repository root, with this environment (sbatch --export=ALL).
#
# Prints "ARRAY_JOB_ID MERGE_JOB_ID" on standard output (messages go to standard error), e.g.
#     read -r array merge < <(scripts/slurm/submit.sh campaigns/smoke.toml /tmp/smoke 4)
# and wait for the merge job (`squeue -h -j $merge` is empty once done); its output says whether
# the gate passed, and the JUnit file is DIR/gate.xml. If a shard fails, the merge job is
# cancelled (--kill-on-invalid-dep=yes) rather than left pending.
#
# Environment:
#   ADAPTMC              the adaptmc binary [default: target/release/adaptmc, built with
#                        `cargo build --release` when missing]
#   ADAPTMC_SLURM_LOGS   directory for the jobs' output files [default: DIR.logs]
#   ADAPTMC_GATE=0       merge but do not gate (needed for campaigns without [[gate]] rules or
#                        with a no_regression_vs rule and no baseline)
#   ADAPTMC_BASELINE     a baseline run directory for the gate's no_regression_vs rules
#   ADAPTMC_RULES        a rules file for the gate [default: the campaign's [[gate]] rules]
#   SBATCH_PARTITION, SBATCH_ACCOUNT, SBATCH_TIMELIMIT, SBATCH_QOS ...: read by sbatch itself
#                        for both jobs; per-shard CPUs go on the #SBATCH lines of
#                        campaign-array.sbatch (or its --cpus-per-task).
set -euo pipefail

usage() {
    echo "usage: $0 CAMPAIGN DIR SHARDS [run args...]" >&2
    exit 2
}
[ $# -ge 3 ] || usage
campaign=$1
dir=$2
shards=$3
shift 3
case $shards in
'' | *[!0-9]*) echo "error: SHARDS must be a positive integer, not '$shards'" >&2; usage ;;
esac
if [ "$shards" -lt 1 ]; then
    echo "error: SHARDS must be at least 1" >&2
    usage
fi
command -v sbatch >/dev/null || { echo "error: sbatch not found: is this a Slurm login node?" >&2; exit 2; }

abspath() { case $1 in /*) printf '%s\n' "$1" ;; *) printf '%s\n' "$PWD/$1" ;; esac; }
[ -f "$campaign" ] || { echo "error: no campaign file $campaign" >&2; exit 2; }
campaign=$(abspath "$campaign")
dir=$(abspath "$dir")
logs=$(abspath "${ADAPTMC_SLURM_LOGS:-$dir.logs}")
adaptmc=${ADAPTMC:-target/release/adaptmc}
[ -z "${ADAPTMC:-}" ] || adaptmc=$(abspath "$adaptmc")

here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
cd "$repo"

if [ ! -e "$adaptmc" ]; then
    echo "$adaptmc is missing: building it with cargo build --release" >&2
    cargo build --release --quiet
fi
[ -x "$adaptmc" ] || { echo "error: no adaptmc binary at $adaptmc (set ADAPTMC to its path)" >&2; exit 2; }
export ADAPTMC
ADAPTMC=$(abspath "$adaptmc")

# Fail here, not in SHARDS tasks, on a campaign file that does not parse.
"$ADAPTMC" validate "$campaign" >/dev/null

mkdir -p "$logs"
array=$(sbatch --parsable --export=ALL --chdir="$repo" --array="0-$((shards - 1))" \
    --output="$logs/%x-%A_%a.out" \
    "$here/campaign-array.sbatch" "$campaign" "$dir" "$@")
array=${array%%;*} # --parsable prints "id" or "id;cluster"
merge=$(sbatch --parsable --export=ALL --chdir="$repo" \
    --dependency="afterok:$array" --kill-on-invalid-dep=yes \
    --output="$logs/%x-%j.out" \
    "$here/merge-gate.sbatch" "$dir")
merge=${merge%%;*}

echo "submitted $campaign as $shards shards into $dir: array job $array, merge+gate job $merge (after $array); output in $logs" >&2
echo "$array $merge"
