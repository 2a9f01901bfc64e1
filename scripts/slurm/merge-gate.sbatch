#!/usr/bin/env bash
# Merge and gate a sharded adaptmc run once its Slurm array job has finished.
#
# scripts/slurm/submit.sh submits it with --dependency=afterok:<array job id>. By hand, from the
# repository root:
#
#     sbatch --dependency=afterok:1234 scripts/slurm/merge-gate.sbatch results/paper-1
#
# It runs, on the run directory DIR:
#   1. `adaptmc status DIR`: exit 0 complete, 1 incomplete (shards missing), 2 damaged; this job
#      stops with that code unless the run is complete and intact;
#   2. `adaptmc merge DIR`: writes summary.parquet and comparisons.parquet from the parts (the
#      last shard already did; merging again is harmless and checks it);
#   3. `adaptmc gate DIR --junit DIR/gate.xml`: the campaign's [[gate]] rules, exit 0 when all
#      pass, 1 when any fails or is inconclusive, 2 on error, and this job exits with that code.
#      Gate exits 2 on a campaign without [[gate]] rules, or with a `no_regression_vs` rule when
#      no baseline is given: then set ADAPTMC_GATE=0 to skip the gate, or ADAPTMC_BASELINE.
#
# Environment:
#   ADAPTMC           the adaptmc binary [default: target/release/adaptmc, built when missing]
#   ADAPTMC_GATE      0 to skip step 3 [default: 1]
#   ADAPTMC_BASELINE  a baseline run directory, passed as `gate --baseline`
#   ADAPTMC_RULES     a rules file, passed as `gate --rules` [default: the campaign's rules]
#
#SBATCH --job-name=adaptmc-merge
#SBATCH --output=slurm-%x-%j.out
#SBATCH --ntasks=1
#SBATCH --time=00:30:00

set -uo pipefail

if [ $# -ne 1 ]; then
    echo "usage: sbatch --dependency=afterok:<array job id> scripts/slurm/merge-gate.sbatch DIR" >&2
    exit 2
fi
dir=$1

adaptmc=${ADAPTMC:-target/release/adaptmc}
if [ ! -e "$adaptmc" ]; then
    echo "$adaptmc is missing: building it with cargo build --release (in $PWD)" >&2
    cargo build --release --quiet || exit 2
fi
if [ ! -x "$adaptmc" ]; then
    echo "error: no adaptmc binary at $adaptmc (set ADAPTMC to its path)" >&2
    exit 2
fi

echo "adaptmc merge+gate: job ${SLURM_JOB_ID:-?} on $(hostname -s), run $dir"

echo "+ $adaptmc status $dir"
"$adaptmc" status "$dir"
rc=$?
case $rc in
0) ;;
1) echo "error: $dir is incomplete (see the missing shards above and the array tasks' output)" >&2; exit 1 ;;
*) echo "error: $dir is damaged or unreadable (adaptmc status exited $rc)" >&2; exit "$rc" ;;
esac

echo "+ $adaptmc merge $dir"
"$adaptmc" merge "$dir" || { rc=$?; echo "error: adaptmc merge exited $rc" >&2; exit "$rc"; }

if [ "${ADAPTMC_GATE:-1}" = 0 ]; then
    echo "gate skipped (ADAPTMC_GATE=0)"
    exit 0
fi
gate=(--junit "$dir/gate.xml")
if [ -n "${ADAPTMC_BASELINE:-}" ]; then gate+=(--baseline "$ADAPTMC_BASELINE"); fi
if [ -n "${ADAPTMC_RULES:-}" ]; then gate+=(--rules "$ADAPTMC_RULES"); fi
echo "+ $adaptmc gate $dir ${gate[*]}"
"$adaptmc" gate "$dir" "${gate[@]}"
rc=$?
echo "adaptmc gate exited $rc (0 all pass, 1 a rule failed or is inconclusive, 2 error)"
exit "$rc"
