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
