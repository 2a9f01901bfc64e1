#!/usr/bin/env bash
# Runs per second of `adaptmc run` on plants other than the paper's, beside the paper's own.
#
# The four campaigns of campaigns/plants/ fly the same settings (the covariance law, 128
# scenarios of input delay uniform in 0-50 ms, a step, 20 s at dt = 1 ms, RK4) on plants of
# different sizes: gtm.toml (the paper's aircraft, 3 states and 1 input: the reference),
# roll2.toml (2 states, 1 input), lateral4.toml (4 states, 1 input) and lateral3x2.toml
# (3 states, 2 inputs). Each is run end to end (`run FILE --out DIR --quiet` into a fresh
# temporary directory: sampling, flights, verdicts, Parquet) and its wall time taken; ROUNDS
# rounds are interleaved, every campaign and binary once a round, the binaries' order swapped
# every other round, so that the shared VM's drift hits every side alike. Besides,
# campaigns/bench.toml (the paper's plant, 512 scenarios, 40 s) is timed in every round: the
# end-to-end speed of docs/performance.md.
#
#     bench/plant-speed.sh [--peer PEER_BINARY] [ADAPTMC_BINARY] [ROUNDS]
#                                                 (defaults: target/release/adaptmc, 3)
#
# How to read it: "runs/s" is the median over the rounds of runs (scenarios x controllers) per
# second of wall time; "spread" is (slowest - fastest) / median of the rounds, a guide to the
# noise (on a shared 2-core VM a few % is usual); "cores" is the median of (user + system CPU
# time) / wall time, the cores the run had: near nproc on a quiet machine, well below it when
# something else (a compile: the header notes rustc processes) took its share, and then the
# runs/s are low and comparisons between rounds unreliable. "x gtm" is the campaign's runs/s
# over plants/gtm.toml's by the same binary: how fast a plant of that size flies beside the
# paper's (gtm's 128 runs take well under a second, so fixed costs, start-up and the Parquet
# files, weigh in it more than in bench.toml's). With --peer, each campaign shows both
# binaries and "new/peer", ADAPTMC_BINARY's runs/s over PEER_BINARY's (above 1: faster). The
# paper's size (3 states, 1 input) flies on the kernel's fixed-size path, the others on its
# general path (`adaptmc validate FILE` says which).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
usage="usage: $0 [--peer PEER_BINARY] [ADAPTMC_BINARY] [ROUNDS]"
peer=
positional=()
while [ $# -gt 0 ]; do
    case $1 in
    --peer)
        [ $# -ge 2 ] || { echo "$0: --peer needs a binary; $usage" >&2; exit 2; }
        peer=$2
        shift 2
        ;;
    --peer=*)
        peer=${1#--peer=}
        shift
        ;;
    -h | --help)
        echo "$usage"
        exit 0
        ;;
    -*)
        echo "$0: unknown option '$1'; $usage" >&2
        exit 2
        ;;
    *)
        positional+=("$1")
        shift
        ;;
    esac
done
[ ${#positional[@]} -le 2 ] || { echo "$0: too many arguments; $usage" >&2; exit 2; }
bin=${positional[0]:-$root/target/release/adaptmc}
rounds=${positional[1]:-3}
for b in "$bin" ${peer:+"$peer"}; do
    [ -f "$b" ] && [ -x "$b" ] || {
        echo "$0: no adaptmc binary at '$b'; build it (cargo build --release) or name one" >&2
        exit 2
    }
done
[[ $rounds =~ ^[1-9][0-9]*$ ]] || {
    echo "$0: ROUNDS must be a positive whole number, not '$rounds'" >&2
    exit 2
}
campaigns=(plants/gtm plants/roll2 plants/lateral4 plants/lateral3x2 bench)
for c in "${campaigns[@]}"; do
    [ -f "$root/campaigns/$c.toml" ] || { echo "$0: campaigns/$c.toml is missing" >&2; exit 2; }
done
sides=(new)
[ -z "$peer" ] || sides=(new peer)
binary() { if [ "$1" = new ]; then echo "$bin"; else echo "$peer"; fi; }
for side in "${sides[@]}"; do # a campaign that does not load fails here, before any timing
    for c in "${campaigns[@]}"; do
        "$(binary "$side")" validate "$root/campaigns/$c.toml" >/dev/null || {
            echo "$0: $(binary "$side") does not load campaigns/$c.toml (its error is above)" >&2
            exit 1
        }
    done
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
TIMEFORMAT=$'%3R\t%3U\t%3S'
times=$work/times.tsv
: >"$times"
{
    echo "machine: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores (nproc)"
    echo "date:    $(date -u '+%Y-%m-%d %H:%M UTC'), $rounds round$([ "$rounds" = 1 ] || echo s)"
    echo "binary:  $bin"
    [ -z "$peer" ] || echo "peer:    $peer"
    echo "load:    $(cut -d' ' -f1-3 /proc/loadavg) (1, 5 and 15 min averages, at the start)"
    builds=$(pgrep -c -x rustc || true)
    [ "$builds" = 0 ] || echo "note:    $builds rustc processes were running at the start (a compile beside the timing)"
}
for round in $(seq "$rounds"); do
    order=("${sides[@]}")
    if [ ${#sides[@]} = 2 ] && [ $((round % 2)) = 0 ]; then order=(peer new); fi
    for c in "${campaigns[@]}"; do
        for side in "${order[@]}"; do
            out=$work/run
            rm -rf "$out"
            # wall, user and system seconds of the whole command, by bash's `time`
            if ! { time "$(binary "$side")" run "$root/campaigns/$c.toml" --out "$out" --quiet \
                >/dev/null 2>"$work/stderr"; } 2>"$work/time"; then
                echo "$0: $(binary "$side") run campaigns/$c.toml failed:" >&2
                cat "$work/stderr" >&2
                exit 1
            fi
            runs=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))['runs'])" "$out/manifest.json")
            printf '%s\t%s\t%s\t%s\t%s\n' "$round" "$side" "$c" "$runs" "$(cat "$work/time")" >>"$times"
        done
    done
    # this round's runs/s, to see drift between rounds
    awk -F'\t' -v round="$round" -v rounds="$rounds" '
        $1 == round { line = line sprintf(" %s%s %.1f,", $3, ($2 == "peer" ? " (peer)" : ""), $4 / $5) }
        END { sub(/,$/, "", line); gsub(/plants\//, "", line); printf "round %d of %d, runs/s:%s\n", round, rounds, line }
    ' "$times" >&2
done
rm -rf "$work/run"
python3 - "$times" "$root/campaigns" "${sides[@]}" <<'EOF'
import statistics, sys, tomllib
times, campaigns, sides = sys.argv[1], sys.argv[2], sys.argv[3:]
# round, side, campaign, runs, wall s, user s, system s
rows = [line.rstrip("\n").split("\t") for line in open(times)]
names = list(dict.fromkeys(r[2] for r in rows))


def size(name):
    """States n and inputs p of a campaign's plant."""
    plant = tomllib.load(open(f"{campaigns}/{name}.toml", "rb")).get("plant", {})
    if "a" not in plant:  # the gtm-pitch preset, or no [plant] (the same)
        return 3, 1
    return len(plant["a"]), len(plant["b"][0])


stats = {}  # (side, name) -> (runs, median runs/s, spread, median cores busy)
for side in sides:
    for name in names:
        mine = [r for r in rows if r[1] == side and r[2] == name]
        rates = [int(r[3]) / float(r[4]) for r in mine]
        cores = [(float(r[5]) + float(r[6])) / float(r[4]) for r in mine]
        med = statistics.median(rates)
        stats[side, name] = (int(mine[0][3]), med, (max(rates) - min(rates)) / med, statistics.median(cores))
plants = [n for n in names if n != "bench"]
ref = "plants/gtm"


def cells(side, name):
    _, med, spread, cores = stats[side, name]
    return f"{med:9.1f} {spread:7.1%} {cores:6.2f} {med / stats[side, ref][1]:7.3f}"


head = f"{'runs/s':>9s} {'spread':>7s} {'cores':>6s} {'x gtm':>7s}"
if sides == ["new"]:
    print(f"{'campaign':12s} {'n':>2s} {'p':>2s} {'runs':>5s} {head}")
    for name in plants:
        n, p = size(name)
        print(f"{name.removeprefix('plants/'):12s} {n:2d} {p:2d} {stats['new', name][0]:5d} {cells('new', name)}")
    runs, med, spread, cores = stats["new", "bench"]
    print(f"\ncampaigns/bench.toml ({runs} runs, the paper's plant, 40 s): {med:.1f} runs/s "
          f"(spread {spread:.1%}, {cores:.2f} cores busy)")
else:
    print(f"{'':24s}{' new ':-^32s}   {' peer ':-^32s}")
    print(f"{'campaign':12s} {'n':>2s} {'p':>2s} {'runs':>5s} {head}   {head} {'new/peer':>9s}")
    for name in plants:
        n, p = size(name)
        ratio = stats["new", name][1] / stats["peer", name][1]
        print(f"{name.removeprefix('plants/'):12s} {n:2d} {p:2d} {stats['new', name][0]:5d} "
              f"{cells('new', name)}   {cells('peer', name)} {ratio:9.3f}")
    (runs, new, sn, cn), (_, old, so, co) = stats["new", "bench"], stats["peer", "bench"]
    ratio = new / old
    verdict = "within 5 %" if ratio >= 0.95 else f"{1 - ratio:.1%} slower: OUTSIDE the 5 % allowed"
    print(f"\ncampaigns/bench.toml ({runs} runs, the paper's plant, 40 s): new {new:.1f} runs/s "
          f"(spread {sn:.1%}, {cn:.2f} cores busy), peer {old:.1f} runs/s (spread {so:.1%}, "
          f"{co:.2f} cores busy), new/peer {ratio:.3f}: {verdict}")
EOF
