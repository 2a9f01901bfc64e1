#!/usr/bin/env bash
# Peak memory of `adaptmc run` as the number of scenarios grows tenfold, twice. Rows stream to
# Parquet a row group at a time, so the peak grows only by what the summary keeps for exact
# quantiles (about 30 numbers a run). Prints one line per size; the README quotes them.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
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
preset = "ocm-cov"

[[controller]]
preset = "mrac"

[dispersion]
delay_ms = { dist = "uniform", low = 0.0, high = 100.0 }
step_rad = { dist = "uniform", low = 0.02, high = 0.15 }
TOML
for samples in 1000 10000 100000; do
  /usr/bin/time -f "%M %e" -o "$tmp/usage" \
    target/release/adaptmc run "$tmp/memory.toml" --samples "$samples" --out "$tmp/run-$samples" --quiet
  read -r rss secs < "$tmp/usage"
  size=$(du -k "$tmp/run-$samples/runs" | cut -f1)
  echo "scenarios $samples, runs $((2 * samples)): peak RSS ${rss} KiB, runs table ${size} KiB, ${secs} s"
done
