#!/usr/bin/env bash
# Counts what the batched kernel executes, noise-free: instructions, loads and stores of the
# kernel's function under valgrind's cachegrind, for campaigns/bench.toml cut to 8 scenarios
# of 10 s, on one thread. Valgrind has no AVX-512, so the kernel runs its AVX2 form (4 lanes).
# Wall times on this shared VM drift from minute to minute; these counts do not, so they
# compare two builds of the kernel exactly (the kernel is bound by its loads and stores of
# the block's state, docs/performance.md).
#
#     bench/kernel-cachegrind.sh target/release/adaptmc [another/adaptmc ...]
#
# Needs valgrind (Debian's package valgrind).
set -euo pipefail
[ $# -ge 1 ] || {
    echo "usage: $0 ADAPTMC_BINARY [ADAPTMC_BINARY ...]" >&2
    exit 2
}
command -v valgrind >/dev/null || {
    echo "$0: valgrind not found; install it (apt-get install valgrind)" >&2
    exit 2
}
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
sed -e 's/^samples = .*/samples = 8/' -e 's/^duration_s = .*/duration_s = 10.0/' \
    "$here/../campaigns/bench.toml" >"$work/small.toml"
printf '%-40s %14s %14s %14s\n' binary instructions loads stores
for bin in "$@"; do
    out="$work/cg.out"
    RAYON_NUM_THREADS=1 valgrind --tool=cachegrind --cache-sim=yes --cachegrind-out-file="$out" \
        "$bin" run "$work/small.toml" --out "$work/run" >/dev/null 2>"$work/valgrind.log" || {
        echo "$0: $bin failed under valgrind:" >&2
        tail -5 "$work/valgrind.log" >&2
        exit 1
    }
    rm -rf "$work/run"
    # The kernel is one function per instruction set and basis size: sum its lines.
    cg_annotate --show=Ir,Dr,Dw "$out" 2>/dev/null | python3 -c '
import re, sys
total = [0, 0, 0]
for line in sys.stdin:
    if "sim::kernel::run_" not in line:
        continue
    counts = re.findall(r"([\d,]+) \(", line)
    for i, c in enumerate(counts[:3]):
        total[i] += int(c.replace(",", ""))
print("%-40s %14d %14d %14d" % (sys.argv[1], *total))' "$bin"
done
