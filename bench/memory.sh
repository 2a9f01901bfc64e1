#!/usr/bin/env bash
# Peak memory (resident set) of `adaptmc run` and of `adaptmc merge` as the campaign grows
# tenfold, twice, up to 100k scenarios x 6 controllers (600k runs). Rows stream to Parquet a part
# at a time and `merge` reads the parts a column at a time, so the peak grows only by what the
# summary keeps for exact quantiles (a few numbers a run). Prints one line per size and command,
# and fails when a peak passes the limit (default 200 MB, or MEMORY_LIMIT_MB). docs/performance.md
# quotes its output.
set -euo pipefail
cd "$(dirname "$0")/.."
limit_mb=${MEMORY_LIMIT_MB:-200}
sizes=${MEMORY_SIZES:-1000 10000 100000}
bin=${ADAPTMC:-target/release/adaptmc}
[ -x "$bin" ] || cargo build --release --quiet
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cat > "$tmp/memory.toml" <<'TOML'
[campaign]
name = "memory"
samples = 1
seed = 1

[sim]
duration_s = 1.0

[[controller]]
preset = "none"

[[controller]]
preset = "mrac"

[[controller]]
preset = "ocm"

[[controller]]
preset = "ocm-cov"

[[controller]]
preset = "ocm-cov-beta0.5"

[[controller]]
preset = "ocm-norm"

[dispersion]
theta_star_scale = { dist = "uniform", low = 0.5, high = 1.5 }
delay_ms = { dist = "uniform", low = 0.0, high = 100.0 }
step_rad = { dist = "uniform", low = 0.02, high = 0.15 }
TOML
over=0
measure() { # LABEL SAMPLES COMMAND...
  local label=$1 samples=$2
  shift 2
  /usr/bin/time -f "%M %e" -o "$tmp/usage" "$@" > /dev/null
  read -r rss secs < "$tmp/usage"
  local mb=$((rss / 1024))
  local size
  size=$(du -k "$tmp/run-$samples/runs" | cut -f1)
  echo "$label: scenarios $samples, runs $((6 * samples)): peak RSS ${mb} MB, runs table $((size / 1024)) MB, ${secs} s"
  if [ "$mb" -ge "$limit_mb" ]; then
    echo "  over the limit of $limit_mb MB" >&2
    over=1
  fi
}
echo "adaptmc $("$bin" --version | cut -d' ' -f2), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
for samples in $sizes; do
  measure "run  " "$samples" "$bin" run "$tmp/memory.toml" --samples "$samples" --out "$tmp/run-$samples" --quiet
  measure "merge" "$samples" "$bin" merge "$tmp/run-$samples"
done
exit $over
