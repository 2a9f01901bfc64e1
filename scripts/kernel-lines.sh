#!/usr/bin/env bash
# Where the batched kernel's instructions, loads and stores go, by the line of the kernel's
# block loop (src/sim/kernel/block.rs) they were inlined from: callgrind counts each instruction
# of the kernel (its AVX2 form, 4 lanes: valgrind has no AVX-512) for campaigns/bench.toml cut
# to 8 scenarios of 10 s on one thread, and addr2line gives each instruction's chain of inlined
# calls. Prints the counts per block-step (one step of a block of 4 lanes, the loop and its
# twin) of each line of the loop, or, given a line as block.rs:LINE, of the calls inside it.
# (The source shown beside a line is the working tree's: build the binary from it.)
#
# With --time, the same table from time instead: `perf record -e cpu-clock` samples the kernel
# flying the bench campaign cut to 64 scenarios (40 s each) on one thread, without valgrind,
# and each line gets its share of the kernel's samples. Counts say what the kernel executes;
# time also says what stalls (an instruction slow on this core counts once in the counts).
#
#     scripts/kernel-lines.sh [--time] [BINARY] [block.rs:LINE ...]
#
# BINARY must have line tables; by default one is built into target/lines (a full build,
# about 10 minutes):
#     CARGO_PROFILE_RELEASE_DEBUG=line-tables-only cargo build --release --target-dir target/lines
# Needs valgrind (Debian's package valgrind), or perf for --time, and addr2line (binutils).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
mode=counts
if [[ ${1:-} == --time ]]; then
    mode=time
    shift
fi
bin=${1:-}
if [[ -z $bin || $bin == block.rs:* ]]; then
    bin=$here/../target/lines/release/adaptmc
    (cd "$here/.." && CARGO_PROFILE_RELEASE_DEBUG=line-tables-only \
        cargo build --release --quiet --bin adaptmc --target-dir target/lines)
else
    shift
fi
[ -x "$bin" ] || {
    echo "$0: no adaptmc binary at $bin" >&2
    exit 2
}
profiler=valgrind
[[ $mode == time ]] && profiler=perf
for tool in $profiler addr2line; do
    command -v $tool >/dev/null || {
        echo "$0: $tool not found; install it (apt-get install valgrind linux-perf binutils)" >&2
        exit 2
    }
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
samples=8 duration=10
[[ $mode == time ]] && samples=64 duration=40
sed -e "s/^samples = .*/samples = $samples/" -e "s/^duration_s = .*/duration_s = $duration.0/" \
    "$here/../campaigns/bench.toml" >"$work/small.toml"
if [[ $mode == time ]]; then
    RAYON_NUM_THREADS=1 perf record -q -e cpu-clock -F 10000 -o "$work/perf.data" \
        "$bin" run "$work/small.toml" --out "$work/run" >/dev/null 2>"$work/perf.log" || {
        echo "$0: $bin failed under perf:" >&2
        tail -5 "$work/perf.log" >&2
        exit 1
    }
    # Each sample as an address of the binary: its executable mapping's start and offset,
    # and the executable segment's address less its offset.
    perf script -i "$work/perf.data" --show-mmap-events -F ip,sym 2>/dev/null >"$work/samples"
    readelf -lW "$bin" | awk '$1 == "LOAD" && / E / {print $2, $3}' >"$work/segment"
else
    RAYON_NUM_THREADS=1 valgrind --tool=callgrind --cache-sim=yes --dump-instr=yes \
        --compress-pos=no --compress-strings=no --callgrind-out-file="$work/cg.out" \
        "$bin" run "$work/small.toml" --out "$work/run" >/dev/null 2>"$work/valgrind.log" || {
        echo "$0: $bin failed under valgrind:" >&2
        tail -5 "$work/valgrind.log" >&2
        exit 1
    }
fi
# Block-steps: 2 blocks of 4 lanes, 1,000 steps a second.
python3 - "$work" "$mode" "$bin" $((samples / 4 * duration * 1000)) "$here/../src/sim/kernel/block.rs" "$@" <<'EOF'
import collections, re, subprocess, sys

work, mode, binary, block_steps, source = sys.argv[1:6]
block_steps = int(block_steps)
targets = sys.argv[6:]
source = open(source).read().splitlines()
events = None
cost = collections.defaultdict(lambda: [0, 0, 0])
in_kernel = skip = False
if mode == "time":
    offset, vaddr = (int(v, 16) for v in open(f"{work}/segment").read().split())
    start = pgoff = None
    for line in open(f"{work}/samples"):
        m = re.search(r"MMAP2? .*\[(0x[0-9a-f]+)\((0x[0-9a-f]+)\) @ (0x[0-9a-f]+) .*r-xp (\S+)", line)
        if m and m.group(4).endswith("/" + binary.rsplit("/", 1)[-1]):
            start, pgoff = int(m.group(1), 16), int(m.group(3), 16)
        elif start is not None and "kernel::run_avx2" in line:
            ip = int(line.split()[0], 16)
            cost[ip - start + pgoff + vaddr - offset][0] += 1
    total = sum(c[0] for c in cost.values())
    if total == 0:
        sys.exit(f"no samples in the kernel's AVX2 form: does {binary} fly it here?")
    block_steps = total / 100  # shares in per cent
for line in open(f"{work}/cg.out") if mode == "counts" else []:
    if line.startswith("events:"):
        events = line.split()[1:]
        want = [events.index(e) for e in ("Ir", "Dr", "Dw")]
    elif line.startswith("fn="):
        in_kernel = "kernel::run_avx2" in line
    elif in_kernel and line.startswith("calls="):
        skip = True  # the next line is the cost of a call, counted in its callee
    elif in_kernel and line.startswith("0x"):
        if skip:
            skip = False
            continue
        fields = line.split()
        values = fields[2:]
        c = cost[int(fields[0], 16)]
        for k, i in enumerate(want):
            c[k] += int(values[i]) if i < len(values) else 0
addresses = sorted(cost)
lines = subprocess.run(
    ["addr2line", "-e", binary, "-i", "-f", "-C", "-a"],
    input="".join(f"{a:#x}\n" for a in addresses), capture_output=True, text=True, check=True,
).stdout.splitlines()
chains, current, i = {}, None, 0
while i < len(lines):
    if lines[i].startswith("0x"):
        current = int(lines[i], 16)
        chains[current] = []
        i += 1
    else:
        # function, then file:line; innermost call first
        chains[current].append(lines[i + 1].rsplit("/", 1)[-1].split(" ")[0])
        i += 2

def table(target):
    rows = collections.defaultdict(lambda: [0, 0, 0])
    for address, c in cost.items():
        frames = chains.get(address, [])
        if target is None:
            ours = [f for f in frames if f.startswith("block.rs:")]
            key = ours[-1] if ours else "(outside block.rs)"
        elif target in frames:
            at = len(frames) - 1 - frames[::-1].index(target)
            key = " < ".join(frames[max(0, at - 2):at][::-1]) or "(the line itself)"
        else:
            continue
        for k in range(3):
            rows[key][k] += c[k]
    total = [sum(r[k] for r in rows.values()) / block_steps for k in range(3)]
    if mode == "time":
        print(f"{target or 'the kernel'}: {total[0]:.1f} % of the kernel's time")
        print(f"  {'time %':>7s}  where")
    else:
        print(f"{target or 'the kernel'}: per block-step {total[0]:.0f} instructions, "
              f"{total[1]:.0f} loads, {total[2]:.0f} stores")
        print(f"  {'instr':>7s} {'loads':>7s} {'stores':>7s}  where")
    for key, r in sorted(rows.items(), key=lambda kv: -kv[1][0])[:25]:
        text = ""
        if target is None and key.startswith("block.rs:") and key[9:].isdigit():
            text = "  " + source[int(key[9:]) - 1].strip()[:60]
        if mode == "time":
            print(f"  {r[0] / block_steps:7.1f}  {key}{text}")
        else:
            print(f"  {r[0] / block_steps:7.0f} {r[1] / block_steps:7.0f} {r[2] / block_steps:7.0f}  {key}{text}")

for t in targets or [None]:
    table(t)
EOF
