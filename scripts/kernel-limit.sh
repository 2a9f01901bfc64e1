#!/usr/bin/env bash
# The lean lane kernel of the numba peer's work (scripts/limit): the numba loop's closed loop,
# law and metrics (ocm-cov, 40 s at dt = 1 ms, RK4, ISE and max |e|, no twin, no verdict), 4
# runs a block in AVX2 lanes. Builds it for this machine (-C target-cpu=native) when needed and
# runs it with the arguments given (--runs, --threads, --repeat, --json, --check). It is a
# ceiling for adaptmc's kernel, which flies a twin and every metric besides (README: Speed).
#
#     scripts/kernel-limit.sh [--runs N] [--threads T] [--repeat R] [--json] [--check]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
(cd "$here/limit" && RUSTFLAGS="-C target-cpu=native" cargo build --release --quiet)
exec "$here/limit/target/release/kernel-limit" "$@"
