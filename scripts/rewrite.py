"""Rewrites a run directory's runs table with pyarrow, as an analyst republishing it would.

Usage: rewrite.py RUN OUT CODEC, where CODEC is "default" (pyarrow's own choice, snappy) or a
codec pyarrow.parquet.write_table takes ("gzip", "lz4", "zstd", ...). Every part listed in
RUN/manifest.json is read with pyarrow and written again with pyarrow.parquet.write_table under
its own file name, into OUT, a copy of RUN.

Why a copy with its own manifest: adaptmc checks every part's size and SHA-256 against the
manifest before `gate` and `replay` read a run (src/run/status.rs, open_complete), and a part
that does not match is damage, not a new version: `status` says so with exit 2, `gate` and
`replay` refuse the run, and `run --resume` flies its scenarios again over the rewritten file.
The code has no way to accept a changed part in place, and should not: the checksums are what
tells a rewritten part from a truncated or corrupted one. So RUN stays as adaptmc wrote it, and
OUT is a run directory of its own whose manifest lists each rewritten part's new size and
SHA-256; everything else in it (campaign file, seed, run id, summary) is RUN's, so OUT is the
same run in another encoding.
"""

import hashlib
import json
import shutil
import sys
from pathlib import Path

import pyarrow.parquet as pq


def digest(path):
    """The size and SHA-256 (hex) of a file, as the manifest records them."""
    sha = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            sha.update(block)
    return path.stat().st_size, sha.hexdigest()


run, out, codec = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
shutil.copytree(run, out)
manifest_path = out / "manifest.json"
manifest = json.loads(manifest_path.read_text())
options = {} if codec == "default" else {"compression": codec}
for part in manifest["parts"]:
    path = out / part["file"]
    table = pq.read_table(run / part["file"])
    pq.write_table(table, path, **options)
    written = pq.ParquetFile(path).metadata.row_group(0).column(0).compression
    if table.num_rows != part["rows"]:
        sys.exit(f"{path}: {table.num_rows} rows where the manifest says {part['rows']}")
    part["bytes"], part["sha256"] = digest(path)
    print(f"{part['file']}: {table.num_rows} rows rewritten with {written}")
tmp = manifest_path.with_name(".manifest.json.tmp")
tmp.write_text(json.dumps(manifest, indent=2))
tmp.replace(manifest_path)
