#!/usr/bin/env bash
# Interop check: two fresh runs of the smoke campaign, read by real Polars, DuckDB and pandas
# from PyPI in a virtual environment (target/interop-venv), with the queries of scripts/interop.py.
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

# A run stopped by SIGINT, then by SIGKILL, is readable by DuckDB and Polars as it stands, and
# --resume completes it.
partial="$root/partial"
interrupt() { # SIGNAL RUN-ARGS...: starts a run, sends SIGNAL after 1.5 s, prints its stderr
  local signal=$1
  shift
  target/release/adaptmc run campaigns/smoke.toml --samples 1500 --out "$partial" --quiet "$@" \
    2> "$root/stderr" &
  local pid=$!
  sleep 1.5
  kill "-$signal" "$pid"
  local code=0
  wait "$pid" || code=$?
  cat "$root/stderr" >&2
  [ "$code" -ne 0 ] || { echo "the run finished before the signal; use more samples" >&2; exit 1; }
}
interrupt INT
kept=$(sed -n 's/^interrupted: \([0-9]*\) of .*/\1/p' "$root/stderr")
[ -n "$kept" ] || { echo "no 'interrupted:' line after SIGINT" >&2; exit 1; }
"$venv/bin/python" scripts/partial.py "$partial" "$kept"
interrupt KILL --resume
"$venv/bin/python" scripts/partial.py "$partial"
target/release/adaptmc run campaigns/smoke.toml --samples 1500 --out "$partial" --quiet --resume
target/release/adaptmc status "$partial"
