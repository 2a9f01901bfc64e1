"""Reads a run directory that was stopped part way (SIGINT, SIGTERM or SIGKILL) with DuckDB and
Polars, as an analyst would before resuming it.

Usage: partial.py DIR [KEPT], where KEPT is the run count adaptmc printed on interruption
("interrupted: KEPT of M runs kept; ..."). Checks that both tools read every complete part and
nothing else: the rows the manifest and its log list (and KEPT, when given), whole scenarios only (every
controller of a scenario), no run twice. Exits non-zero on a mismatch.
"""

import json
import sys
from pathlib import Path

import duckdb
import polars as pl


def check(condition, message):
    if not condition:
        print(f"FAIL: {message}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {message}")


run = Path(sys.argv[1])
manifest = json.loads((run / "manifest.json").read_text())
# A partial run's parts: the manifest's, and those its log adds since (complete lines only: a
# kill may cut the last one short).
log = run / "manifest.parts.jsonl"
if log.exists():
    text = log.read_text()
    for line in text[: text.rfind("\n") + 1].splitlines():
        part = json.loads(line)
        if part not in manifest["parts"]:
            manifest["parts"].append(part)
listed = sum(part["rows"] for part in manifest["parts"])
controllers = len(manifest["controllers"])
check(manifest["status"] == "partial", f"the manifest says partial ({len(manifest['parts'])} parts)")
if len(sys.argv) > 2:
    check(listed == int(sys.argv[2]), f"the manifest lists the {sys.argv[2]} runs adaptmc kept")

glob = str(run / "runs" / "*.parquet")
con = duckdb.connect()
rows, distinct, scenarios = con.execute(
    f"""SELECT count(*), count(DISTINCT (scenario, controller)), count(DISTINCT scenario)
        FROM read_parquet('{glob}')"""
).fetchone()
check(rows == listed, f"duckdb reads the {listed} runs of the complete parts")
check(distinct == rows, "duckdb finds no run twice")
check(rows == scenarios * controllers, "duckdb finds whole scenarios only")

frame = pl.read_parquet(glob)
check(frame.height == listed, f"polars reads the {listed} runs too")
print("partial: all checks passed")
