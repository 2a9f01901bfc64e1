#!/usr/bin/env bash
# Fails if the release binary holds a SIMD intrinsic as a function of its own. The kernel's
# 4- and 8-lane operations are AVX2 and AVX-512 intrinsics (src/sim/kernel/lanes.rs), which
# become single instructions only where they inline into the kernel's function compiled for
# that instruction set; code that reaches them through a call the compiler leaves out of line
# (`std::array::from_fn`, a closure handed to an iterator adapter) turns each into a call of
# its own, and once made the 8-lane kernel 2.5x slower. Such a call shows in the symbol table.
#
#     scripts/check-simd-inlined.sh [ADAPTMC_BINARY]     (default: target/release/adaptmc)
set -euo pipefail
bin=${1:-$(dirname "$0")/../target/release/adaptmc}
[ -f "$bin" ] || {
    echo "$0: no binary at $bin; build it with cargo build --release" >&2
    exit 2
}
outlined=$(nm -C "$bin" | grep -E 'core_arch::x86(_64)?::(avx|avx2|fma|avx512[a-z]*|sse[0-9a-z]*)::_mm' || true)
if [ -n "$outlined" ]; then
    echo "$0: SIMD intrinsics compiled as functions of their own in $bin (a kernel path that" >&2
    echo "calls them through code that does not inline; write it as a plain loop):" >&2
    echo "$outlined" >&2
    exit 1
fi
echo "check-simd-inlined: no SIMD intrinsic left out of line in $bin"
