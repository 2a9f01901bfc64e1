"""Queries adaptmc's Parquet output with Polars, DuckDB and pandas, as analysts do.

Usage: interop.py ROOT, where ROOT holds two runs of the smoke campaign, ROOT/smoke/a and
ROOT/smoke/b (different seeds). Every check compares a DataFrame tool's answer with what adaptmc
wrote itself (summary.parquet) or with another tool's answer; it exits non-zero on a mismatch.
"""

import json
import sys
from pathlib import Path

import duckdb
import pandas as pd
import polars as pl
import pyarrow.parquet as pq


def check(condition, message):
    if not condition:
        print(f"FAIL: {message}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {message}")


root = Path(sys.argv[1])
a, b = root / "smoke" / "a", root / "smoke" / "b"
manifest = json.loads((a / "manifest.json").read_text())
samples, controllers = manifest["samples"], manifest["controllers"]

# Polars: failure rate per controller, against adaptmc's own summary.
runs = pl.read_parquet(a / "runs" / "*.parquet")
check(runs.height == samples * len(controllers), f"polars reads {runs.height} rows")
rates = (
    runs.group_by("controller")
    .agg(pl.col("failed").mean().alias("rate"), pl.len().alias("runs"))
    .sort("controller")
)
summary = pl.read_parquet(a / "summary.parquet").sort("controller")
joined = rates.join(summary.select("controller", "failure_rate", "runs"), on="controller")
check(joined.height == len(controllers), "every controller is in the summary")
check(
    (joined["rate"] - joined["failure_rate"]).abs().max() < 1e-12,
    "polars failure rates equal summary.parquet's",
)
print(rates)

# Polars: a join of two controllers on the scenario (common random numbers).
pair = runs.filter(pl.col("controller") == "ocm").join(
    runs.filter(pl.col("controller") == "ocm-cov"), on="scenario", suffix="_cov"
)
check(pair.height == samples, "ocm and ocm-cov pair on every scenario")
check((pair["delay_ms"] == pair["delay_ms_cov"]).all(), "paired rows fly the same delay")
wins = pair.filter(pl.col("failed") & ~pl.col("failed_cov")).height
print(f"scenarios ocm fails and ocm-cov passes: {wins}")

# Polars: one glob over both runs reads as one table with one schema.
both = pl.scan_parquet(str(root / "**" / "runs" / "*.parquet")).collect()
check(both.height == 2 * samples * len(controllers), f"polars glob reads {both.height} rows")
check(both["seed"].n_unique() == 2, "the glob spans both runs (two seeds)")

# DuckDB: the same questions in SQL.
con = duckdb.connect()
glob_a = str(a / "runs" / "*.parquet")
sql_rates = con.execute(
    f"""SELECT controller, avg(failed::INT) AS rate, count(*) AS runs
        FROM read_parquet('{glob_a}') GROUP BY controller ORDER BY controller"""
).fetchall()
check(
    all(abs(r - p) < 1e-12 for (_, r, _), p in zip(sql_rates, rates["rate"].to_list())),
    "duckdb failure rates equal polars'",
)
paired = con.execute(
    f"""SELECT count(*), sum(CASE WHEN x.delay_ms = y.delay_ms THEN 1 ELSE 0 END)
        FROM read_parquet('{glob_a}') x JOIN read_parquet('{glob_a}') y USING (scenario)
        WHERE x.controller = 'mrac' AND y.controller = 'ocm-norm'"""
).fetchone()
check(paired == (samples, samples), "duckdb joins mrac and ocm-norm on scenario")
glob_all = str(root / "**" / "runs" / "*.parquet")
count, seeds = con.execute(
    f"SELECT count(*), count(DISTINCT seed) FROM read_parquet('{glob_all}')"
).fetchone()
check(count == 2 * samples * len(controllers) and seeds == 2, "duckdb glob spans both runs")
toml = con.execute(
    f"""SELECT decode(value) FROM parquet_kv_metadata('{glob_a}')
        WHERE decode(key) = 'adaptmc.campaign_toml'"""
).fetchone()[0]
check(toml == (a / "campaign.toml").read_text(), "the campaign file is in the Parquet metadata")

# pandas (pyarrow engine): the same table, units in the field metadata.
frame = pd.read_parquet(a / "runs")
check(len(frame) == samples * len(controllers), "pandas reads every row")
schema = pq.read_schema(next((a / "runs").glob("*.parquet")))
check(schema.field("delay_ms").metadata == {b"unit": b"ms"}, "units are in the field metadata")
print("interop: all checks passed")
