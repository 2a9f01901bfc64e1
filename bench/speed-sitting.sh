#!/usr/bin/env bash
# adaptmc beside the numba peer, side by side in one sitting: ROUNDS rounds of `adaptmc bench
# --json` (the kernel alone), the numba peer (bench/numba-bench.sh --json) and `adaptmc run
# campaigns/bench.toml` end to end (wall time of the whole command: sampling, flights,
# verdicts, Parquet), interleaved so that a shared machine's drift hits every side alike; then
# the best and the median of each and the ratios of the medians (docs/performance.md).
#
#     bench/speed-sitting.sh [ADAPTMC_BINARY] [ROUNDS]     (defaults: target/release/adaptmc, 5)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${1:-$here/../target/release/adaptmc}
rounds=${2:-5}
[ -x "$bin" ] || {
    echo "$0: no adaptmc binary at $bin; build it (cargo build --release) or name one" >&2
    exit 2
}
[[ $rounds =~ ^[1-9][0-9]*$ ]] || {
    echo "$0: ROUNDS must be a positive whole number, not '$rounds'" >&2
    exit 2
}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "$(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores of $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $rounds rounds" >&2
for round in $(seq "$rounds"); do
    "$bin" bench --json >"$work/bench.$round.json"
    "$here/numba-bench.sh" --json >"$work/numba.$round.json"
    rm -rf "$work/run"
    start=$(date +%s.%N)
    "$bin" run "$here/../campaigns/bench.toml" --out "$work/run" --quiet >/dev/null
    end=$(date +%s.%N)
    echo "{\"wall_s\": $(awk "BEGIN { print $end - $start }")}" >"$work/run.$round.json"
    echo "round $round of $rounds done" >&2
done
python3 - "$work" "$rounds" <<'EOF'
import json, statistics, sys
work, rounds = sys.argv[1], int(sys.argv[2])
load = lambda name: [json.load(open(f"{work}/{name}.{r}.json")) for r in range(1, rounds + 1)]
bench, numba, run = load("bench"), load("numba"), load("run")
runs = bench[0]["runs"]
steps = bench[0]["steps_per_run"]
sides = {
    # runs/s, run-steps/s (adaptmc counts each run's twin, numba flies none)
    f"adaptmc bench, kernel ({bench[0]['isa']}, 2 threads)": [(b["runs_per_s"], b["run_steps_per_s"]) for b in bench],
    "adaptmc bench, kernel, one thread": [(b["run_steps_per_s_one_thread"] / (steps * b["copies_per_run"]), b["run_steps_per_s_one_thread"]) for b in bench],
    "numba peer (no twin)": [(n["runs_per_s"], n["run_steps_per_s"]) for n in numba],
    "adaptmc run campaigns/bench.toml (end to end)": [(runs / r["wall_s"], runs / r["wall_s"] * steps * 2) for r in run],
}
print(f"{'':48s} {'runs/s best':>12s} {'median':>8s} {'run-steps/s best':>17s} {'median':>9s}")
median = {}
for name, values in sides.items():
    rs, ss = [v[0] for v in values], [v[1] for v in values]
    median[name] = (statistics.median(rs), statistics.median(ss))
    print(f"{name:48s} {max(rs):12.0f} {median[name][0]:8.0f} {max(ss):17.3e} {median[name][1]:9.3e}")
k, n, e = (median[list(sides)[i]] for i in (0, 2, 3))
print(f"\nmedians: kernel run-steps/s {k[1] / n[1]:.2f}x numba's; run end to end {e[0] / n[0]:.2f}x numba's runs/s, "
      f"taking {k[0] / e[0]:.2f}x the kernel's time for the same flights")
EOF
