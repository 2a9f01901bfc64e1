"""Queries adaptmc's Parquet output with Polars, DuckDB and pandas, as analysts do.

Usage: interop.py ROOT, where ROOT holds two runs of the smoke campaign, ROOT/smoke/a and
ROOT/smoke/b (different seeds). The queries docs/runs-table.md shows analysts run here as
written there, on these runs, and so do a few more (scripts/readme-python.py runs the
README's own). Every check compares a
DataFrame tool's answer with what adaptmc wrote itself (summary.parquet, comparisons.parquet)
or with another tool's answer; it exits non-zero on a mismatch.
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

def close(x, y):
    return abs(x - y) <= 1e-12 * max(1.0, abs(x), abs(y))


summary = pl.read_parquet(a / "summary.parquet").sort("controller")
comparisons = pl.read_parquet(a / "comparisons.parquet")
# Every comparison row names the run it came from, so that a glob over many runs keeps it.
for run in (a, b):
    m = json.loads((run / "manifest.json").read_text())
    rows = pl.read_parquet(run / "comparisons.parquet")
    named = rows.select("campaign", "run_id", "campaign_sha256").unique().rows()
    check(
        named == [(m["campaign"], m["run_id"], m["campaign_sha256"])],
        f"comparisons.parquet of {run.name} names its campaign, run and campaign file",
    )

# docs/runs-table.md, Polars: failure rate and the 90th percentile of the pitch rate per controller.
runs = pl.read_parquet(a / "runs" / "*.parquet")
check(runs.height == samples * len(controllers), f"polars reads {runs.height} rows")
readme = runs.group_by("controller").agg(
    pl.col("failed").mean().alias("failure_rate"),
    pl.col("max_abs_q").quantile(0.9).alias("max_abs_q_p90"),
).sort("failure_rate")
print(readme)
joined = readme.join(
    summary.select("controller", "failure_rate", "max_abs_q_p90", "runs"),
    on="controller",
    suffix="_summary",
)
check(joined.height == len(controllers), "every controller is in the summary")
check(
    all(close(x, y) for x, y in zip(joined["failure_rate"], joined["failure_rate_summary"])),
    "polars failure rates equal summary.parquet's",
)
check(readme["failure_rate"].is_sorted(), "the answer is sorted by failure rate")
# The docs' query takes Polars' default quantile, the nearest order statistic; the summary's
# interpolates between the two nearest (numpy's default). The same query with linear
# interpolation gives the summary's number, and the docs' is one of the two it lies between.
linear = runs.group_by("controller").agg(
    pl.col("max_abs_q").quantile(0.9, interpolation="linear").alias("linear")
)
joined = joined.join(linear, on="controller")
check(
    all(close(x, y) for x, y in zip(joined["linear"], joined["max_abs_q_p90_summary"])),
    "polars' linear p90 of max_abs_q equals summary.parquet's max_abs_q_p90",
)
for controller, nearest in zip(joined["controller"], joined["max_abs_q_p90"]):
    values = runs.filter(pl.col("controller") == controller)["max_abs_q"].drop_nulls().sort()
    h = 0.9 * (len(values) - 1)
    below, above = values[int(h)], values[min(int(h) + 1, len(values) - 1)]
    check(nearest in (below, above), f"{controller}: the docs' p90 is an order statistic")

# Polars: a join of two controllers on the scenario (common random numbers), and the
# scenarios where they disagree, against comparisons.parquet's counts.
pair = runs.filter(pl.col("controller") == "ocm").join(
    runs.filter(pl.col("controller") == "ocm-cov"), on="scenario", suffix="_cov"
)
check(pair.height == samples, "ocm and ocm-cov pair on every scenario")
check((pair["delay_ms"] == pair["delay_ms_cov"]).all(), "paired rows fly the same delay")
only_ocm = pair.filter(pl.col("failed") & ~pl.col("failed_cov")).height
only_cov = pair.filter(~pl.col("failed") & pl.col("failed_cov")).height
compared = comparisons.filter(
    (pl.col("controller_a") == "ocm") & (pl.col("controller_b") == "ocm-cov")
)
check(compared.height == 1, "comparisons.parquet pairs ocm and ocm-cov")
check(
    (only_ocm, only_cov) == (compared["only_a_failed"][0], compared["only_b_failed"][0]),
    f"scenarios only ocm fails ({only_ocm}) and only ocm-cov fails ({only_cov}) are "
    "comparisons.parquet's only_a_failed and only_b_failed",
)
rates = (
    runs.group_by("controller")
    .agg(pl.col("failed").mean().alias("rate"), pl.len().alias("runs"))
    .sort("controller")
)

# Polars: one glob over both runs reads as one table with one schema.
both = pl.scan_parquet(str(root / "**" / "runs" / "*.parquet")).collect()
check(both.height == 2 * samples * len(controllers), f"polars glob reads {both.height} rows")
check(both["seed"].n_unique() == 2, "the glob spans both runs (two seeds)")

# DuckDB: the same questions in SQL.
con = duckdb.connect()
glob_a = str(a / "runs" / "*.parquet")

# docs/runs-table.md, DuckDB: the scenarios where OCM and OCM with covariance disagree, the first five by
# delay, and how many there are.
disagree = f"""SELECT a.scenario, a.delay_ms, a.failed AS ocm_failed, b.failed AS ocm_cov_failed
FROM read_parquet('{glob_a}') a
JOIN read_parquet('{glob_a}') b USING (scenario)
WHERE a.controller = 'ocm' AND b.controller = 'ocm-cov' AND a.failed <> b.failed"""
first = con.execute(disagree + "\nORDER BY a.delay_ms LIMIT 5;").fetchall()
print(first)
expected = (
    pair.filter(pl.col("failed") != pl.col("failed_cov"))
    .sort("delay_ms")
    .select("scenario", "delay_ms", "failed", "failed_cov")
    .head(5)
    .rows()
)
check(first == expected, "duckdb's first disagreements by delay are polars'")
(count,) = con.execute(f"SELECT count(*) FROM ({disagree})").fetchone()
check(count == only_ocm + only_cov, f"duckdb counts the {count} disagreements comparisons has")

# docs/runs-table.md, DuckDB: why Theorem 1's bound is null. Every smoke run flies a delay, and beta > 0
# comes first in the list of broken conditions for ocm-cov-beta0.5.
notes = con.execute(
    f"""SELECT controller, rho_bound_note, count(*) AS runs
FROM read_parquet('{glob_a}')
WHERE controller LIKE 'ocm-cov%' GROUP BY ALL ORDER BY ALL;"""
).fetchall()
print(notes)
check(
    notes == [("ocm-cov", "input delay", samples), ("ocm-cov-beta0.5", "beta > 0", samples)],
    "duckdb gives the docs' reasons for a null rho_bound",
)
(bounded,) = con.execute(
    f"""SELECT count(*) FROM read_parquet('{glob_a}')
        WHERE (rho_bound IS NULL) = (rho_bound_note IS NULL)"""
).fetchone()
check(bounded == 0, "rho_bound is null exactly where rho_bound_note says why")

# docs/runs-table.md, DuckDB: a glob over every run, against each run's summary.parquet.
glob_all = str(root / "**" / "runs" / "*.parquet")
by_run = con.execute(
    f"""SELECT run_id, controller, avg(failed::INT) AS failure_rate
FROM read_parquet('{glob_all}') GROUP BY ALL ORDER BY ALL;"""
).fetchall()
summaries = (
    pl.concat([pl.read_parquet(r / "summary.parquet") for r in (a, b)])
    .select("run_id", "controller", "failure_rate")
    .sort("run_id", "controller")
    .rows()
)
check(
    len(by_run) == len(summaries) == 2 * len(controllers)
    and all(x[:2] == y[:2] and close(x[2], y[2]) for x, y in zip(by_run, summaries)),
    "duckdb's failure rate per run and controller over the glob equals both summaries'",
)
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
count, seeds = con.execute(
    f"SELECT count(*), count(DISTINCT seed) FROM read_parquet('{glob_all}')"
).fetchone()
check(count == 2 * samples * len(controllers) and seeds == 2, "duckdb glob spans both runs")
toml = con.execute(
    f"""SELECT decode(value) FROM parquet_kv_metadata('{glob_a}')
        WHERE decode(key) = 'adaptmc.campaign_toml'"""
).fetchone()[0]
check(toml == (a / "campaign.toml").read_text(), "the campaign file is in the Parquet metadata")

# docs/runs-table.md, pandas (pyarrow engine): the same table, units in the field metadata.
frame = pd.read_parquet(a / "runs")
check(len(frame) == samples * len(controllers), "pandas reads every row")
pandas_rates = frame.groupby("controller")["failed"].mean().sort_index()
check(
    all(close(x, y) for x, y in zip(pandas_rates, rates["rate"].to_list())),
    "pandas failure rates equal polars'",
)
schema = pq.read_schema(next((a / "runs").glob("*.parquet")))
check(schema.field("delay_ms").metadata == {b"unit": b"ms"}, "units are in the field metadata")
print("interop: all checks passed")
