#!/usr/bin/env bash
# Interop check: two fresh runs of the smoke campaign, read by real Polars, DuckDB and pandas
# from PyPI in a virtual environment (target/interop-venv), with the queries of scripts/interop.py;
# runs stopped by signals read as they stand; and a run rewritten by pyarrow in every common codec
# read back by adaptmc's gate and replay.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${ADAPTMC_VENV:-target/interop-venv}
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r scripts/interop-requirements.txt
# The binary `cargo test --release` builds (dev-dependencies unify some features, so a plain
# `cargo build --release` after the tests would compile arrow and parquet a second time).
cargo test --release --no-run --quiet
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
target/release/adaptmc run campaigns/smoke.toml --samples 40 --out "$root/smoke/a" --quiet
target/release/adaptmc run campaigns/smoke.toml --samples 40 --seed 7 --out "$root/smoke/b" --quiet
"$venv/bin/python" scripts/interop.py "$root"

# The README's Python examples print what the README shows, on the run its tour makes.
mkdir "$root/tour"
cp -r campaigns "$root/tour/"
bin=$PWD/target/release/adaptmc
(cd "$root/tour" && "$bin" run campaigns/smoke.toml --quiet)
"$venv/bin/python" scripts/readme-python.py README.md "$root/tour"

# A run stopped by SIGINT, then by SIGKILL, is readable by DuckDB and Polars as it stands, and
# --resume completes it.
partial="$root/partial"
listed() { # the number of parts the manifest and its log list
  local n m
  n=$(grep -s -c '"file": "runs/' "$partial/manifest.json" || true)
  m=$(cat "$partial/manifest.parts.jsonl" 2> /dev/null | wc -l)
  echo "$((${n:-0} + m))"
}
interrupt() { # SIGNAL RUN-ARGS...: starts a run, sends SIGNAL once it has recorded one more
  # part than it started with (however slow the machine), prints its stderr
  local signal=$1
  shift
  local before
  before=$(listed)
  target/release/adaptmc run campaigns/smoke.toml --samples 1500 --out "$partial" --quiet "$@" \
    2> "$root/stderr" &
  local pid=$!
  local waited=0
  while [ "$(listed)" -le "$before" ] && kill -0 "$pid" 2> /dev/null && [ "$waited" -lt 6000 ]; do
    sleep 0.1
    waited=$((waited + 1))
  done
  kill "-$signal" "$pid" 2> /dev/null || true
  local code=0
  wait "$pid" || code=$?
  cat "$root/stderr" >&2
  [ "$code" -ne 0 ] || { echo "the run finished before the signal; use more samples" >&2; exit 1; }
  [ "$(listed)" -gt "$before" ] || { echo "no part recorded in 10 minutes" >&2; exit 1; }
}
interrupt INT
kept=$(sed -n 's/^interrupted: \([0-9]*\) of .*/\1/p' "$root/stderr")
[ -n "$kept" ] || { echo "no 'interrupted:' line after SIGINT" >&2; exit 1; }
"$venv/bin/python" scripts/partial.py "$partial" "$kept"
interrupt KILL --resume
"$venv/bin/python" scripts/partial.py "$partial"
target/release/adaptmc run campaigns/smoke.toml --samples 1500 --out "$partial" --quiet --resume
target/release/adaptmc status "$partial"

# A run whose runs table pyarrow rewrote, with its defaults (snappy) and with gzip, lz4 and zstd,
# each into a copy of the run directory with its manifest updated (scripts/rewrite.py says why a
# copy): its status is complete, gate gives the verdicts it gives on adaptmc's own files (the
# rewrite as the run and as the baseline), show finds the same summary, reasons and worst rows,
# and replay finds every row it flies unchanged. Two
# parts, so that each part keeps its name.
rewrites="$root/rewrites"
original="$rewrites/original"
target/release/adaptmc run campaigns/smoke.toml --samples 300 --out "$original" --quiet
cat > "$rewrites/rules.toml" <<'RULES'
[[gate]]
controller = "ocm-cov"
metric = "failure_rate"
max = 0.5
confidence = 0.9

[[gate]]
metric = "max_abs_q"
quantile = 0.5
max = 100.0

[[gate]]
metric = "failure_rate"
no_regression_vs = "baseline"
RULES
verdicts() { # RUN BASELINE: gate's verdicts on RUN against BASELINE, as one line of JSON
  target/release/adaptmc gate "$1" --rules "$rewrites/rules.toml" --baseline "$2" --json |
    "$venv/bin/python" -c 'import json, sys; print(json.dumps(json.load(sys.stdin)["verdicts"]))'
}
shown() { # RUN: what `adaptmc show` finds in RUN (but its paths), as one line of JSON
  target/release/adaptmc show "$1" --json | "$venv/bin/python" -c '
import json, sys
d = json.load(sys.stdin)
worst = [(w["scenario"], w["controller"], w["value"], w["failure_reason"]) for w in d["worst"]]
print(json.dumps([d["summary"], d["failure_reasons"], d["comparisons"], worst]))'
}
expected=$(verdicts "$original" "$original")
expected_show=$(shown "$original")
for codec in default gzip lz4 zstd; do
  copy="$rewrites/$codec"
  "$venv/bin/python" scripts/rewrite.py "$original" "$copy" "$codec"
  target/release/adaptmc status "$copy"
  for run_and_baseline in "$copy $original" "$original $copy"; do
    # shellcheck disable=SC2086 # two paths without spaces (mktemp's)
    [ "$(verdicts $run_and_baseline)" = "$expected" ] ||
      { echo "FAIL: gate $run_and_baseline ($codec) gives other verdicts" >&2; exit 1; }
  done
  [ "$(shown "$copy")" = "$expected_show" ] ||
    { echo "FAIL: show of the $codec rewrite finds other rows" >&2; exit 1; }
  for scenario in 0 299; do
    for controller in none mrac ocm ocm-cov ocm-cov-beta0.5 ocm-norm; do
      out=$(target/release/adaptmc replay "$copy" --scenario "$scenario" --controller "$controller") ||
        { echo "$out" >&2; echo "FAIL: replay of the $codec rewrite" >&2; exit 1; }
    done
  done
  echo "ok: pyarrow's $codec rewrite: complete, the same verdicts and show, every replay matches"
done
