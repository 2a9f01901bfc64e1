#!/usr/bin/env bash
# One shard of an adaptmc campaign for each task of a Slurm array job.
#
# Usually submitted by scripts/slurm/submit.sh, which also chains the merge+gate job
# (scripts/slurm/merge-gate.sbatch) after the array. By hand, from the repository root:
#
#     sbatch --array=0-7 scripts/slurm/campaign-array.sbatch campaigns/paper.toml results/paper-1 [--samples 400 --seed 3]
#
# Arguments: CAMPAIGN (the campaign file) DIR (the run directory, shared by every task: give a
# path on a file system all the nodes see) and any further `adaptmc run` arguments, which every
# task gets identically (they must be the same for all shards: adaptmc checks the campaign, seed
# and samples of each shard against the run it joins).
#
# Each task runs `adaptmc run CAMPAIGN --out DIR --quiet [args...]`. adaptmc reads
# SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_COUNT itself and flies shard
# (ID - MIN) of COUNT, so --array=0-7 and --array=1-8 both split the campaign 8 ways. The last shard
# to finish merges the run (summary.parquet, comparisons.parquet). Do not thin the array with a
# step (--array=0-15:2) or a list with gaps: COUNT must be the number of shards. A limit on the
# tasks running at once (--array=0-15%4) is fine.
#
# To fly one failed shard K of N again, give the shard explicitly (a one-task array would
# otherwise be read as shard 0 of 1), with the same run arguments:
#
#     sbatch --array=0 scripts/slurm/campaign-array.sbatch CAMPAIGN DIR --shard K/N --resume [args...]
#
# Environment: ADAPTMC, the adaptmc binary [default: target/release/adaptmc under the directory
# the job starts in, built with `cargo build --release` when missing]. When the job has
# --cpus-per-task (sbatch -c N), adaptmc gets --threads N; otherwise it uses the CPUs it may run on.
# A requeued task (SLURM_RESTART_COUNT > 0) adds --resume to finish its shard rather than fail on
# the files its first attempt left.
#
# Change the #SBATCH lines below (or override them on the sbatch command line) to fit the
# cluster: time limit, partition, account, memory, CPUs. Output goes to the directory the job
# starts in unless --output says otherwise (submit.sh puts it beside DIR).
#
#SBATCH --job-name=adaptmc-shard
#SBATCH --output=slurm-%x-%A_%a.out
#SBATCH --ntasks=1
#SBATCH --time=04:00:00
# #SBATCH --cpus-per-task=8
# #SBATCH --mem-per-cpu=1G
# #SBATCH --partition=batch

set -euo pipefail

if [ $# -lt 2 ]; then
    echo "usage: sbatch --array=0-<N-1> scripts/slurm/campaign-array.sbatch CAMPAIGN DIR [run args...]" >&2
    exit 2
fi
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
    echo "error: not a Slurm array task: submit with sbatch --array=0-<N-1>, one task a shard (or use scripts/slurm/submit.sh)" >&2
    exit 2
fi

campaign=$1
dir=$2
shift 2

adaptmc=${ADAPTMC:-target/release/adaptmc}
if [ ! -e "$adaptmc" ]; then
    echo "$adaptmc is missing: building it with cargo build --release (in $PWD)" >&2
    cargo build --release --quiet
fi
if [ ! -x "$adaptmc" ]; then
    echo "error: no adaptmc binary at $adaptmc (set ADAPTMC to its path)" >&2
    exit 2
fi

extra=()
case " $* " in
*" --threads "* | *" --threads="*) ;;
*) if [ -n "${SLURM_CPUS_PER_TASK:-}" ]; then extra+=(--threads "$SLURM_CPUS_PER_TASK"); fi ;;
esac
case " $* " in
*" --resume "*) ;;
*) if [ "${SLURM_RESTART_COUNT:-0}" -gt 0 ]; then extra+=(--resume); fi ;;
esac

echo "adaptmc shard: array job ${SLURM_ARRAY_JOB_ID:-?} task $SLURM_ARRAY_TASK_ID" \
    "(tasks ${SLURM_ARRAY_TASK_MIN:-?}..${SLURM_ARRAY_TASK_MAX:-?}, count ${SLURM_ARRAY_TASK_COUNT:-?})" \
    "on $(hostname -s), started $(date -u +%FT%TZ)"
cmd=("$adaptmc" run "$campaign" --out "$dir" --quiet "${extra[@]}" "$@")
echo "+ ${cmd[*]}"
start=$SECONDS
"${cmd[@]}"
echo "adaptmc shard: task $SLURM_ARRAY_TASK_ID done in $((SECONDS - start)) s"
