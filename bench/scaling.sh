#!/usr/bin/env bash
# Times `adaptmc run` on a campaign at growing sample counts and prints a Markdown table:
# wall time, runs per second and seconds per 1,000 scenarios, which stay level when time grows
# linearly in samples. docs/performance.md quotes:
#
#     bench/scaling.sh campaigns/bench.toml 1000 10000 100000
#
# Builds the release binary first (or uses $ADAPTMC); each run writes to a temporary directory.
set -euo pipefail
cd "$(dirname "$0")/.."
campaign=${1:?usage: bench/scaling.sh CAMPAIGN SAMPLES...}
shift
[ $# -gt 0 ] || { echo "usage: bench/scaling.sh CAMPAIGN SAMPLES..." >&2; exit 2; }
if [ -z "${ADAPTMC:-}" ]; then
    cargo build --release --quiet
    ADAPTMC=target/release/adaptmc
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "| scenarios | runs | wall s | runs/s | s per 1,000 scenarios |"
echo "|---:|---:|---:|---:|---:|"
for n in "$@"; do
    start=$(date +%s.%N)
    "$ADAPTMC" run "$campaign" --samples "$n" --out "$out/$n" --quiet
    end=$(date +%s.%N)
    runs=$(python3 -c "import json; print(json.load(open('$out/$n/manifest.json'))['runs'])")
    python3 -c "
w = $end - $start
print(f'| {$n:,} | {$runs:,} | {w:.1f} | {$runs / w:.0f} | {1000 * w / $n:.2f} |')"
    rm -rf "${out:?}/$n"
done
