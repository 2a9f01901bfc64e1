#!/usr/bin/env bash
# Where the batched kernel's time goes, by leaving its parts out: builds HEAD with
# scripts/kernel-parts.patch applied (in a temporary git worktree, into target/parts), whose
# environment variable ADAPTMC_PARTS_SKIP leaves out the letters' parts of every block step:
#   r  the lane recorder of the metrics and the verdict (and the sample handed to it)
#   b  the recorder's body (it still takes the sample and hands over stopped lanes)
#   s  the stiffness estimate (the plant's own bound is used)
#   t  the twin (its control, its RK4 passes, its distance and rescaling)
# and times `adaptmc bench --threads 1 --runs 128` for each variant in interleaved rounds on
# one core, so that the shared VM's drift hits each alike. Prints each variant's median runs a
# second and the share of the whole kernel's time that leaving its parts out saves. The
# variants compute wrong metrics and verdicts: they are for timing only, never for results.
#
#     scripts/kernel-parts.sh [ROUNDS] [VARIANT ...]     (defaults: 3; - r b s t rt rst)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/.." && pwd)
rounds=${1:-3}
[[ $rounds =~ ^[1-9][0-9]*$ ]] || {
    echo "$0: ROUNDS must be a positive whole number, not '$rounds'" >&2
    exit 2
}
shift || true
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(- r b s t rt rst)
for v in "${variants[@]}"; do
    [[ $v == - || $v =~ ^[rbst]+$ ]] || {
        echo "$0: a variant is '-' (the whole kernel) or letters of r, b, s, t, not '$v'" >&2
        exit 2
    }
done
work=$(mktemp -d)
tree="$work/tree"
trap 'git -C "$repo" worktree remove --force "$tree" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git -C "$repo" worktree add --detach --quiet "$tree" HEAD
git -C "$tree" apply "$here/kernel-parts.patch" || {
    echo "$0: scripts/kernel-parts.patch no longer applies to HEAD's kernel; update it" >&2
    exit 1
}
echo "building HEAD with the parts switches into target/parts ..." >&2
(cd "$tree" && cargo build --release --quiet --bin adaptmc --target-dir "$repo/target/parts")
bin="$repo/target/parts/release/adaptmc"
core=$(($(nproc) - 1))
echo "$(date -u '+%Y-%m-%d %H:%M UTC'), core $core of $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $rounds rounds" >&2
for round in $(seq "$rounds"); do
    for v in "${variants[@]}"; do
        skip=${v#-}
        ADAPTMC_PARTS_SKIP=$skip taskset -c "$core" "$bin" bench --threads 1 --runs 128 --repeat 1 --json \
            >"$work/$v.$round.json"
    done
done
python3 - "$work" "$rounds" "${variants[@]}" <<'PY'
import json, statistics, sys
work, rounds, variants = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
med = {v: statistics.median(json.load(open(f"{work}/{v}.{r}.json"))["runs_per_s"] for r in range(1, rounds + 1))
       for v in variants}
whole = med.get("-")
print(f"{'left out':10s} {'runs/s (median, one thread)':>28s} {'time saved':>11s}")
for v in variants:
    saved = f"{1 - whole / med[v]:10.0%}" if whole else ""
    print(f"{v:10s} {med[v]:28.0f} {saved:>11s}")
PY
