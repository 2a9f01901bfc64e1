#!/usr/bin/env bash
# The lean lane kernel of scripts/limit (the README's ceiling for the batched kernel) flies the
# same closed loop as adaptmc: its lints are clean, and its ISE_θ and max |e| at 0 and 50 ms of
# delay agree with `adaptmc simulate --controller ocm-cov` to 1e-9 relative. Skipped where the
# machine has no AVX2 and FMA (the lean kernel is written in their instructions).
#
#     scripts/check-kernel-limit.sh [ADAPTMC_BINARY]     (default: target/release/adaptmc)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${1:-$here/../target/release/adaptmc}
[ -x "$bin" ] || {
    echo "$0: no adaptmc binary at $bin; build it with cargo build --release" >&2
    exit 2
}
if ! grep -qw avx2 /proc/cpuinfo || ! grep -qw fma /proc/cpuinfo; then
    echo "check-kernel-limit: skipped, this machine has no AVX2 and FMA"
    exit 0
fi
(cd "$here/limit" && cargo fmt -- --check && RUSTFLAGS="-C target-cpu=native" cargo clippy --release --quiet -- -D warnings)
lean=$("$here/kernel-limit.sh" --check)
for ms in 0 50; do
    "$bin" simulate --controller ocm-cov --delay-ms "$ms" --json >"${TMPDIR:-/tmp}/adaptmc-limit-$ms.json"
done
python3 - "$lean" "${TMPDIR:-/tmp}" <<'PY'
import json, re, sys
lean, tmp = sys.argv[1], sys.argv[2]
bad = 0
for ms in (0, 50):
    line = next(l for l in lean.splitlines() if f"delay {ms} ms" in l)
    ise, max_e = (float(v) for v in re.findall(r"(?:ise_theta|max_abs_e) (\S+)", line))
    ref = json.load(open(f"{tmp}/adaptmc-limit-{ms}.json"))
    for name, got, want in (("ise_theta", ise, ref["ise_theta"]), ("max_abs_e", max_e, ref["max_abs_e"])):
        rel = abs(got - want) / abs(want)
        ok = rel <= 1e-9
        bad += not ok
        print(f"check-kernel-limit: {ms} ms {name}: lean {got:.12e}, adaptmc {want:.12e} ({rel:.1e} relative) {'ok' if ok else 'DIFFERS'}")
sys.exit(1 if bad else 0)
PY
