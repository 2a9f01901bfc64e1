#!/usr/bin/env bash
# The lean lane kernel of the numba peer's work (scripts/limit): the numba loop's closed loop,
# law and metrics (ocm-cov, 40 s at dt = 1 ms, RK4, ISE and max |e|, no twin, no verdict), 4
# runs a block in AVX2 lanes. Builds it for this machine (-C target-cpu=native) when needed and
# runs it with the arguments given. It is a ceiling for adaptmc's kernel, which flies a twin and
# every metric besides (README: Speed); --twin, --metrics and --bookkeeping add those, in the
# same lean form, and --general (with all three) takes the law's and gain's parameters in
# adaptmc's general form.
#
#     scripts/kernel-limit.sh [--runs N] [--threads T] [--repeat R] [--json] [--check]
#         [--twin] [--metrics] [--bookkeeping] [--general]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
(cd "$here/limit" && RUSTFLAGS="-C target-cpu=native" cargo build --release --quiet)
exec "$here/limit/target/release/kernel-limit" "$@"
